/* The stages of `nerfc export mesh` timed one by one, for tuning the atlas and the texture:
 *   bench_mesh MODEL OUT.glb [CACHE.ply] [TEXTURE_SIZE]
 * The surface (export mesh's defaults without colours: method, pieces, --faces) is read from
 * CACHE.ply when that exists (a PLY this program wrote, model frame), else made and written
 * there; then the UV atlas, the texel map and the texture are made and timed, and OUT.glb
 * written in the dataset's frame as export mesh writes it. */
#include "core/fs.h"
#include "core/log.h"
#include "export/gltf.h"
#include "export/mesh.h"
#include "export/mesh_texture.h"
#include "export/mesh_uv.h"
#include "scene/frame.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static int read_cache(const char *path, nrf_mesh *m) {
    memset(m, 0, sizeof *m);
    FILE *f = fopen(path, "rb");
    if (!f) return 0;
    char line[256];
    int nv = 0, nf = 0;
    while (fgets(line, sizeof line, f) && strcmp(line, "end_header\n")) {
        sscanf(line, "element vertex %d", &nv);
        sscanf(line, "element face %d", &nf);
    }
    m->n_verts = nv, m->n_tris = nf;
    m->pos = malloc(12 * (size_t)nv), m->normal = malloc(12 * (size_t)nv);
    m->tri = malloc(12 * (size_t)nf);
    for (int v = 0; v < nv; v++) {
        float r[6];
        if (fread(r, 4, 6, f) != 6) return fclose(f), 0;
        memcpy(m->pos + 3 * (size_t)v, r, 12), memcpy(m->normal + 3 * (size_t)v, r + 3, 12);
    }
    for (int t = 0; t < nf; t++) {
        unsigned char c;
        if (fread(&c, 1, 1, f) != 1 || fread(m->tri + 3 * (size_t)t, 4, 3, f) != 3)
            return fclose(f), 0;
    }
    fclose(f);
    return 1;
}

int main(int argc, char **argv) {
    if (argc < 3) {
        fprintf(stderr, "usage: bench_mesh MODEL OUT.glb [CACHE.ply] [TEXTURE_SIZE]\n");
        return 2;
    }
    nrf_model m;
    if (nrf_model_load(&m, argv[1], 256, 0) != NRF_OK) {
        fprintf(stderr, "bench_mesh: %s\n", nrf_last_error());
        return 1;
    }
    const char *cache = argc > 3 ? argv[3] : NULL;
    int size = argc > 4 ? atoi(argv[4]) : 2048;
    nrf_mesh_opts o;
    nrf_mesh_opts_default(&o);
    nrf_mesh mesh;
    double t0 = nrf_now();
    if (!cache || !read_cache(cache, &mesh)) {
        o.colors = 0;
        nrf_mesh_info info;
        if (nrf_export_mesh(&m, &o, &mesh, &info) != NRF_OK) {
            fprintf(stderr, "bench_mesh: %s\n", nrf_last_error());
            return 1;
        }
        if (cache && nrf_mesh_write_ply(&mesh, cache) != NRF_OK) return 1;
        printf("surface: %d triangles (marching cubes %d) in %.1fs\n", mesh.n_tris, info.mc_tris,
               nrf_now() - t0);
    }
    t0 = nrf_now();
    nrf_uv_info ui;
    if (nrf_mesh_uv_atlas(&mesh, size, 2, &ui) != NRF_OK) {
        fprintf(stderr, "bench_mesh: %s\n", nrf_last_error());
        return 1;
    }
    printf("atlas: %d charts, fill %.3f, %.1f texels per unit, %d vertices, in %.1fs\n", ui.charts,
           ui.fill, ui.texels_per_unit, mesh.n_verts, nrf_now() - t0);
    t0 = nrf_now();
    nrf_texel_map tm;
    if (nrf_texel_map_build(&mesh, 2, &tm) != NRF_OK) return 1;
    printf("texel map: %zu inside, %zu border in %.1fs\n", tm.n_inside, tm.n_border,
           nrf_now() - t0);
    t0 = nrf_now();
    nrf_color_opts co;
    memset(&co, 0, sizeof co);
    co.cams = m.train_cams, co.n_cams = m.train_cams ? m.n_images : 0;
    float side = 0;
    for (int a = 0; a < 3; a++)
        side = side > m.aabb[a + 3] - m.aabb[a] ? side : m.aabb[a + 3] - m.aabb[a];
    co.window = co.tolerance = 2.0f * side / 255.0f;
    co.progress = 1;
    nrf_color_info ci;
    if (nrf_mesh_bake_texture(&m, &mesh, &tm, &co, &ci) != NRF_OK) {
        fprintf(stderr, "bench_mesh: %s\n", nrf_last_error());
        return 1;
    }
    printf("texture: %d views, %zu unseen in %.1fs\n", ci.views, ci.unseen, nrf_now() - t0);
    nrf_texel_map_free(&tm);
    float inv[12];
    nrf_frame_inverse(m.frame, inv);
    for (int v = 0; v < mesh.n_verts; v++) {
        nrf_frame_point(inv, mesh.pos + 3 * (size_t)v);
        nrf_frame_dir(inv, mesh.normal + 3 * (size_t)v);
    }
    float up[3] = {m.frame[8], m.frame[9], m.frame[10]};
    if (nrf_mesh_write_gltf(&mesh, argv[2], 1, up) != NRF_OK) return 1;
    nrf_mesh_free(&mesh);
    nrf_model_free(&m);
    return 0;
}
