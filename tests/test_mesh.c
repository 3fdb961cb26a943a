/* Mesh and point export: marching cubes on analytic fields (radius, closedness, winding,
 * volume), the PLY / OBJ writers read back, silhouettes of exported meshes rasterised into
 * cameras against analytic or dataset masks, and an end-to-end export from a model trained
 * briefly on the built-in scene. With NRF_SHARED_DATA/lego_400 (as ctest sets it), the mesh of a
 * lego model (NRF_LEGO_MODEL=FILE.nrf, or one trained here for a few hundred steps) must match the
 * test-view alpha masks in silhouette. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>

#include "nrf_test.h"

#include "core/fs.h"
#include "core/log.h"
#include "export/gltf.h"
#include "export/mesh.h"
#include "export/mesh_clean.h"
#include "export/mesh_texture.h"
#include "export/mesh_tsdf.h"
#include "export/mesh_uv.h"
#include "export/points.h"
#include "io/image.h"
#include "model/view.h"
#include "scene/synth.h"
#include "train/train.h"

#include <cjson/cJSON.h>
#include <math.h>
#include <omp.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

static char g_dir[256];

static int setup(void **state) {
    (void)state;
    snprintf(g_dir, sizeof g_dir, "/tmp/nrf_test_mesh_XXXXXX");
    if (!mkdtemp(g_dir)) return -1;
    nrf_log_set_quiet(1);
    return 0;
}

static int teardown(void **state) {
    (void)state;
    char cmd[600];
    snprintf(cmd, sizeof cmd, "rm -rf '%s'", g_dir);
    return system(cmd) == 0 ? 0 : -1;
}

/* ---- mesh checks ---- */

static int cmp_i64(const void *a, const void *b) {
    int64_t x = *(const int64_t *)a, y = *(const int64_t *)b;
    return x < y ? -1 : x > y;
}

/* Closed and consistently wound: every directed edge a->b occurs exactly once and its
 * reverse b->a exactly once (so every undirected edge is shared by exactly two triangles that
 * traverse it in opposite directions). Returns the number of offending edges. */
static size_t count_bad_edges(const nrf_mesh *m) {
    size_t n = 3 * (size_t)m->n_tris;
    int64_t *e = malloc(sizeof(int64_t) * n);
    for (int t = 0; t < m->n_tris; t++)
        for (int k = 0; k < 3; k++) {
            int64_t a = m->tri[3 * t + k], b = m->tri[3 * t + (k + 1) % 3];
            e[3 * (size_t)t + k] = (a << 32) | b;
        }
    qsort(e, n, sizeof *e, cmp_i64);
    size_t bad = 0;
    for (size_t i = 0; i < n; i++) {
        if (i + 1 < n && e[i + 1] == e[i]) bad++; /* directed edge used twice */
        int64_t a = e[i] >> 32, b = e[i] & 0xffffffff;
        int64_t rev = (b << 32) | a;
        if (!bsearch(&rev, e, n, sizeof *e, cmp_i64)) bad++; /* no partner */
        if (a == b) bad++;
    }
    free(e);
    return bad;
}

static double signed_volume(const nrf_mesh *m) {
    double v = 0;
    for (int t = 0; t < m->n_tris; t++) {
        const float *a = m->pos + 3 * m->tri[3 * t], *b = m->pos + 3 * m->tri[3 * t + 1],
                    *c = m->pos + 3 * m->tri[3 * t + 2];
        v += (double)a[0] * ((double)b[1] * c[2] - (double)b[2] * c[1]) -
             (double)a[1] * ((double)b[0] * c[2] - (double)b[2] * c[0]) +
             (double)a[2] * ((double)b[0] * c[1] - (double)b[1] * c[0]);
    }
    return v / 6.0;
}

/* values r - |p - c| on an n^3 grid over [-1, 1]^3 (inside positive) */
static float *sphere_grid(int n, const float c[3], float r, float org[3], float sp[3]) {
    float *v = malloc(sizeof(float) * (size_t)n * n * n);
    for (int a = 0; a < 3; a++) org[a] = -1.0f, sp[a] = 2.0f / (float)(n - 1);
    for (int k = 0; k < n; k++)
        for (int j = 0; j < n; j++)
            for (int i = 0; i < n; i++) {
                float x = org[0] + sp[0] * i - c[0], y = org[1] + sp[1] * j - c[1],
                      z = org[2] + sp[2] * k - c[2];
                v[i + n * (j + (size_t)n * k)] = r - sqrtf(x * x + y * y + z * z);
            }
    return v;
}

static void test_sphere(void **state) {
    (void)state;
    const int n = 48;
    const float c[3] = {0.05f, -0.03f, 0.02f}, r = 0.6f;
    float org[3], sp[3];
    float *v = sphere_grid(n, c, r, org, sp);
    int dims[3] = {n, n, n};
    nrf_mesh m;
    assert_int_equal(nrf_marching_cubes(&m, v, dims, org, sp, 0.0f), NRF_OK);
    assert_true(m.n_tris > 1000);
    assert_null(m.rgb);
    double max_err = 0, min_dot = 1;
    for (int i = 0; i < m.n_verts; i++) {
        const float *p = m.pos + 3 * i, *nn = m.normal + 3 * i;
        double d[3] = {p[0] - c[0], p[1] - c[1], p[2] - c[2]};
        double l = sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
        if (fabs(l - r) > max_err) max_err = fabs(l - r);
        double dot = (d[0] * nn[0] + d[1] * nn[1] + d[2] * nn[2]) / l;
        if (dot < min_dot) min_dot = dot;
    }
    double vol = signed_volume(&m), want = 4.0 / 3.0 * M_PI * r * r * r;
    size_t bad = count_bad_edges(&m);
    fprintf(stderr,
            "sphere: %d vertices, %d triangles, max radius error %.4f (half cell %.4f), "
            "volume %.5f vs %.5f, %zu bad edges, min normal.radial %.4f\n",
            m.n_verts, m.n_tris, max_err, 0.5 * sp[0], vol, want, bad, min_dot);
    assert_true(max_err <= 0.5 * sp[0]);
    assert_int_equal(bad, 0);
    assert_true(vol > 0);
    assert_true(fabs(vol - want) <= 0.02 * want);
    assert_true(min_dot > 0.99); /* normals point outwards */
    /* Euler characteristic of a sphere */
    assert_int_equal(m.n_verts - 3 * m.n_tris / 2 + m.n_tris, 2);
    nrf_mesh_free(&m);
    free(v);
}

/* Random values exercise every case of the table, the ambiguous ones included: the surface
 * must still be closed and consistently wound (the border is kept outside). */
static void test_noise_closed(void **state) {
    (void)state;
    const int n = 24;
    float *v = malloc(sizeof(float) * n * n * n);
    nrf_rng rng;
    nrf_rng_init(&rng, 42, 7);
    int seen[256] = {0};
    for (int k = 0; k < n; k++)
        for (int j = 0; j < n; j++)
            for (int i = 0; i < n; i++) {
                int border = !i || !j || !k || i == n - 1 || j == n - 1 || k == n - 1;
                v[i + n * (j + n * k)] = border ? -1.0f : nrf_rng_f32(&rng) - 0.5f;
            }
    for (int k = 1; k < n - 2; k++)
        for (int j = 1; j < n - 2; j++)
            for (int i = 1; i < n - 2; i++) {
                static const int off[8][3] = {{0, 0, 0}, {1, 0, 0}, {1, 1, 0}, {0, 1, 0},
                                              {0, 0, 1}, {1, 0, 1}, {1, 1, 1}, {0, 1, 1}};
                int cube = 0;
                for (int q = 0; q < 8; q++)
                    if (v[i + off[q][0] + n * (j + off[q][1] + n * (k + off[q][2]))] < 0)
                        cube |= 1 << q;
                seen[cube] = 1;
            }
    int cases = 0;
    for (int q = 0; q < 256; q++) cases += seen[q];
    int dims[3] = {n, n, n};
    float org[3] = {0, 0, 0}, sp[3] = {1, 1, 1};
    nrf_mesh m;
    assert_int_equal(nrf_marching_cubes(&m, v, dims, org, sp, 0.0f), NRF_OK);
    size_t bad = count_bad_edges(&m);
    fprintf(stderr, "noise: %d of 256 cases, %d triangles, %zu bad edges, volume %.1f\n", cases,
            m.n_tris, bad, signed_volume(&m));
    assert_true(cases >= 250);
    assert_int_equal(bad, 0);
    assert_true(signed_volume(&m) > 0);
    nrf_mesh_free(&m);
    /* edge cases: nothing inside, everything inside but the border, tiny grids */
    for (int i = 0; i < n * n * n; i++) v[i] = -1;
    assert_int_equal(nrf_marching_cubes(&m, v, dims, org, sp, 0.0f), NRF_OK);
    assert_int_equal(m.n_tris, 0);
    nrf_mesh_free(&m);
    int bad_dims[3] = {1, n, n};
    assert_int_equal(nrf_marching_cubes(&m, v, bad_dims, org, sp, 0.0f), NRF_ERR_ARG);
    free(v);
}

/* ---- writers ---- */

typedef struct {
    int n_verts, n_faces, has_normal, has_rgb, has_uv;
    char texture[256]; /* the TextureFile comment's name, or "" */
    long data_at;
} ply_header;

static int parse_ply_header(FILE *f, ply_header *h) {
    memset(h, 0, sizeof *h);
    char line[256];
    int props = 0, in_vertex = 0;
    if (!fgets(line, sizeof line, f) || strcmp(line, "ply\n")) return -1;
    if (!fgets(line, sizeof line, f) || strcmp(line, "format binary_little_endian 1.0\n"))
        return -1;
    while (fgets(line, sizeof line, f)) {
        if (!strcmp(line, "end_header\n")) {
            h->data_at = ftell(f);
            return props >= 3 ? 0 : -1;
        }
        if (sscanf(line, "element vertex %d", &h->n_verts) == 1) {
            in_vertex = 1;
        } else if (sscanf(line, "element face %d", &h->n_faces) == 1) {
            in_vertex = 0;
        } else if (in_vertex && !strncmp(line, "property float ", 15)) {
            /* x y z, then nx ny nz and / or s t, in that order */
            const char *want[] = {"x\n", "y\n", "z\n", "nx\n", "ny\n", "nz\n", "s\n", "t\n"};
            if (props == 3 && !strcmp(line + 15, "s\n")) props = 6;
            if (props >= 8 || strcmp(line + 15, want[props])) return -1;
            if (props == 5) h->has_normal = 1;
            if (props == 7) h->has_uv = 1;
            props++;
        } else if (in_vertex && !strncmp(line, "property uchar ", 15)) {
            h->has_rgb++;
        } else if (!in_vertex && !strcmp(line, "property list uchar int vertex_indices\n")) {
        } else if (!strncmp(line, "comment TextureFile ", 20)) {
            snprintf(h->texture, sizeof h->texture, "%s", line + 20);
            h->texture[strcspn(h->texture, "\n")] = 0;
        } else if (strncmp(line, "comment", 7)) {
            return -1;
        }
    }
    return -1;
}

/* Reads a PLY written by nrf_mesh_write_ply back and compares it with m. */
static void check_ply(const char *path, const nrf_mesh *m) {
    FILE *f = fopen(path, "rb");
    assert_non_null(f);
    ply_header h;
    assert_int_equal(parse_ply_header(f, &h), 0);
    assert_int_equal(h.n_verts, m->n_verts);
    assert_int_equal(h.n_faces, m->tri ? m->n_tris : 0);
    assert_int_equal(h.has_normal, m->normal != NULL);
    assert_int_equal(h.has_rgb, m->rgb ? 3 : 0);
    int textured = m->uv && m->tex;
    assert_int_equal(h.has_uv, textured);
    if (textured) {
        /* the image beside the file, named in the header */
        const char *slash = strrchr(path, '/');
        char png[700];
        snprintf(png, sizeof png, "%.*s/%s", (int)(slash - path), path, h.texture);
        assert_true(nrf_file_exists(png));
    }
    for (int v = 0; v < m->n_verts; v++) {
        float p[8];
        uint8_t c[3];
        int nf = (m->normal ? 6 : 3) + (textured ? 2 : 0);
        assert_int_equal(fread(p, 4, nf, f), nf);
        assert_memory_equal(p, m->pos + 3 * v, 12);
        if (m->normal) assert_memory_equal(p + 3, m->normal + 3 * v, 12);
        if (textured) {
            const float *st = p + (m->normal ? 6 : 3);
            assert_true(st[0] == m->uv[2 * v] && fabsf(st[1] - (1.0f - m->uv[2 * v + 1])) < 1e-7f);
        }
        if (m->rgb) {
            assert_int_equal(fread(c, 1, 3, f), 3);
            assert_memory_equal(c, m->rgb + 3 * v, 3);
        }
    }
    for (int t = 0; m->tri && t < m->n_tris; t++) {
        uint8_t cnt;
        int32_t idx[3];
        assert_int_equal(fread(&cnt, 1, 1, f), 1);
        assert_int_equal(cnt, 3);
        assert_int_equal(fread(idx, 4, 3, f), 3);
        assert_memory_equal(idx, m->tri + 3 * t, 12);
    }
    assert_int_equal(fgetc(f), EOF); /* nothing after the data */
    fclose(f);
}

static void check_obj(const char *path, const nrf_mesh *m) {
    FILE *f = fopen(path, "r");
    assert_non_null(f);
    char line[512];
    int nv = 0, nn = 0, nf = 0, nt = 0, textured = m->uv && m->tex, mtllib = 0, usemtl = 0;
    double max_err = 0;
    while (fgets(line, sizeof line, f)) {
        float x, y, z, r, g, b;
        int a[9];
        if (!strncmp(line, "mtllib ", 7)) mtllib++;
        if (!strncmp(line, "usemtl ", 7)) usemtl++;
        if (!strncmp(line, "vt ", 3)) {
            assert_int_equal(sscanf(line + 3, "%f %f", &x, &y), 2);
            assert_true(nt < m->n_verts);
            assert_true(fabsf(x - m->uv[2 * nt]) < 1e-6f &&
                        fabsf(y - (1 - m->uv[2 * nt + 1])) < 1e-6f);
            nt++;
            continue;
        }
        if (textured && !strncmp(line, "f ", 2)) {
            assert_int_equal(sscanf(line + 2, "%d/%d/%d %d/%d/%d %d/%d/%d", a, a + 1, a + 2, a + 3,
                                    a + 4, a + 5, a + 6, a + 7, a + 8),
                             9);
            for (int k = 0; k < 9; k++) assert_int_equal(a[k], m->tri[3 * nf + k / 3] + 1);
            nf++;
            continue;
        }
        if (!strncmp(line, "v ", 2)) {
            int k = sscanf(line + 2, "%f %f %f %f %f %f", &x, &y, &z, &r, &g, &b);
            assert_int_equal(k, m->rgb ? 6 : 3);
            assert_true(nv < m->n_verts);
            const float *p = m->pos + 3 * nv;
            max_err = fmax(max_err, fabs(x - p[0]) + fabs(y - p[1]) + fabs(z - p[2]));
            if (m->rgb) assert_true(fabs(r * 255.0f - m->rgb[3 * nv]) < 0.6f);
            nv++;
        } else if (!strncmp(line, "vn ", 3)) {
            assert_int_equal(sscanf(line + 3, "%f %f %f", &x, &y, &z), 3);
            nn++;
        } else if (!strncmp(line, "f ", 2)) {
            assert_int_equal(
                sscanf(line + 2, "%d//%d %d//%d %d//%d", a, a + 1, a + 2, a + 3, a + 4, a + 5), 6);
            for (int k = 0; k < 3; k++) {
                assert_int_equal(a[2 * k], m->tri[3 * nf + k] + 1);
                assert_int_equal(a[2 * k + 1], a[2 * k]);
            }
            nf++;
        }
    }
    fclose(f);
    assert_int_equal(nv, m->n_verts);
    assert_int_equal(nn, m->normal ? m->n_verts : 0);
    assert_int_equal(nf, m->n_tris);
    assert_int_equal(nt, textured ? m->n_verts : 0);
    assert_int_equal(mtllib, textured);
    assert_int_equal(usemtl, textured);
    assert_true(max_err < 1e-5);
}

static void test_writers(void **state) {
    (void)state;
    const int n = 16;
    const float c[3] = {0, 0, 0};
    float org[3], sp[3];
    float *v = sphere_grid(n, c, 0.5f, org, sp);
    int dims[3] = {n, n, n};
    nrf_mesh m;
    assert_int_equal(nrf_marching_cubes(&m, v, dims, org, sp, 0.0f), NRF_OK);
    free(v);
    m.rgb = malloc(3 * (size_t)m.n_verts);
    for (int i = 0; i < 3 * m.n_verts; i++) m.rgb[i] = (uint8_t)(i * 37);
    char ply[512], obj[512], bad[512];
    snprintf(ply, sizeof ply, "%s/s.ply", g_dir);
    snprintf(obj, sizeof obj, "%s/s.OBJ", g_dir);
    assert_int_equal(nrf_mesh_write(&m, ply), NRF_OK);
    check_ply(ply, &m);
    assert_int_equal(nrf_mesh_write(&m, obj), NRF_OK);
    check_obj(obj, &m);
    /* a point cloud: no face element */
    nrf_mesh pc = m;
    pc.tri = NULL;
    assert_int_equal(nrf_mesh_write_ply(&pc, ply), NRF_OK);
    check_ply(ply, &pc);
    /* errors leave nothing behind */
    snprintf(bad, sizeof bad, "%s/s.stl", g_dir);
    assert_int_equal(nrf_mesh_write(&m, bad), NRF_ERR_ARG);
    assert_false(nrf_file_exists(bad));
    snprintf(bad, sizeof bad, "%s/no/such/dir/s.ply", g_dir);
    assert_int_equal(nrf_mesh_write(&m, bad), NRF_ERR_IO);
    assert_non_null(strstr(nrf_last_error(), bad));
    nrf_mesh_free(&m);
}

/* ---- clean-up, simplification, atlas, texture, glTF ---- */

static void look_at_cam(nrf_camera *cam, float az, float el, float radius, int w, float focal);

/* Two spheres on one grid: a big one and a floater. */
static float *two_spheres_grid(int n, float r_small, float org[3], float sp[3]) {
    const float c1[3] = {-0.2f, 0, 0}, c2[3] = {0.7f, 0.6f, 0.5f};
    float *v = malloc(sizeof(float) * (size_t)n * n * n);
    for (int a = 0; a < 3; a++) org[a] = -1.0f, sp[a] = 2.0f / (float)(n - 1);
    for (int k = 0; k < n; k++)
        for (int j = 0; j < n; j++)
            for (int i = 0; i < n; i++) {
                float p[3] = {org[0] + sp[0] * i, org[1] + sp[1] * j, org[2] + sp[2] * k};
                float d1 = 0, d2 = 0;
                for (int a = 0; a < 3; a++) {
                    d1 += (p[a] - c1[a]) * (p[a] - c1[a]);
                    d2 += (p[a] - c2[a]) * (p[a] - c2[a]);
                }
                v[i + n * (j + (size_t)n * k)] = fmaxf(0.6f - sqrtf(d1), r_small - sqrtf(d2));
            }
    return v;
}

static void test_components_simplify(void **state) {
    (void)state;
    const int n = 64;
    float org[3], sp[3];
    float *v = two_spheres_grid(n, 0.12f, org, sp);
    int dims[3] = {n, n, n};
    nrf_mesh m;
    assert_int_equal(nrf_marching_cubes(&m, v, dims, org, sp, 0.0f), NRF_OK);
    free(v);
    int *sizes, np;
    assert_int_equal(nrf_mesh_component_sizes(&m, &sizes, &np), NRF_OK);
    assert_int_equal(np, 2);
    double small_frac = (double)sizes[1] / m.n_tris;
    fprintf(stderr, "two spheres: %d triangles, pieces %d and %d (%.3f)\n", m.n_tris, sizes[0],
            sizes[1], small_frac);
    free(sizes);
    /* keep everything, then drop below 5%: the floater (about 4%) goes */
    int nc, nk, dropped, before = m.n_tris;
    assert_int_equal(nrf_mesh_keep_components(&m, 0, 0.0f, &nc, &nk, &dropped), NRF_OK);
    assert_int_equal(nk, 2);
    assert_int_equal(m.n_tris, before);
    assert_int_equal(nrf_mesh_keep_components(&m, 0, 0.05f, &nc, &nk, &dropped), NRF_OK);
    assert_int_equal(nc, 2);
    assert_int_equal(nk, 1);
    assert_int_equal(dropped, (int)lround(small_frac * before));
    assert_int_equal(count_bad_edges(&m), 0);
    for (int i = 0; i < m.n_verts; i++) assert_true(m.pos[3 * i] < 0.45f); /* all of the big one */
    double vol0 = signed_volume(&m);
    /* simplification: at most the target, still closed, the same volume within 1% */
    int target = m.n_tris / 8;
    assert_int_equal(nrf_mesh_simplify(&m, target), NRF_OK);
    double vol1 = signed_volume(&m);
    fprintf(stderr, "simplified to %d triangles (target %d): volume %.5f -> %.5f, %zu bad edges\n",
            m.n_tris, target, vol0, vol1, count_bad_edges(&m));
    assert_true(m.n_tris <= target && m.n_tris > target / 2);
    assert_int_equal(count_bad_edges(&m), 0);
    assert_true(fabs(vol1 - vol0) < 0.01 * vol0);
    /* the vertices stay on the sphere (meshopt keeps the surviving ones where they were) */
    for (int i = 0; i < m.n_verts; i++) {
        const float *p = m.pos + 3 * i;
        double r = sqrt((p[0] + 0.2) * (p[0] + 0.2) + p[1] * p[1] + p[2] * p[2]);
        assert_true(fabs(r - 0.6) < 0.5 * sp[0]);
    }
    /* keep_n: the largest only, even when the others are large */
    v = two_spheres_grid(n, 0.3f, org, sp);
    nrf_mesh m2;
    assert_int_equal(nrf_marching_cubes(&m2, v, dims, org, sp, 0.0f), NRF_OK);
    free(v);
    assert_int_equal(nrf_mesh_keep_components(&m2, 1, 0.0f, &nc, &nk, &dropped), NRF_OK);
    assert_int_equal(nk, 1);
    assert_true(dropped > 0);
    nrf_mesh_free(&m2);
    nrf_mesh_free(&m);
}

/* Texel coverage of a UV atlas: how many triangles cover each texel centre (strictly inside). */
static int max_texel_coverage(const nrf_mesh *m, int *n_covered) {
    int W = m->tex_w, H = m->tex_h;
    uint8_t *cov = calloc((size_t)W * H, 1);
    for (int t = 0; t < m->n_tris; t++) {
        float P[3][2];
        for (int k = 0; k < 3; k++) {
            P[k][0] = m->uv[2 * m->tri[3 * t + k]] * W;
            P[k][1] = m->uv[2 * m->tri[3 * t + k] + 1] * H;
        }
        float area =
            (P[1][0] - P[0][0]) * (P[2][1] - P[0][1]) - (P[1][1] - P[0][1]) * (P[2][0] - P[0][0]);
        if (area == 0) continue;
        float sg = area > 0 ? 1.0f : -1.0f, eps = 1e-3f * fabsf(area);
        for (int y = 0; y < H; y++)
            for (int x = 0; x < W; x++) {
                float px = x + 0.5f, py = y + 0.5f;
                float w0 = sg * ((P[1][0] - P[0][0]) * (py - P[0][1]) -
                                 (P[1][1] - P[0][1]) * (px - P[0][0]));
                float w1 = sg * ((P[2][0] - P[1][0]) * (py - P[1][1]) -
                                 (P[2][1] - P[1][1]) * (px - P[1][0]));
                float w2 = sg * ((P[0][0] - P[2][0]) * (py - P[2][1]) -
                                 (P[0][1] - P[2][1]) * (px - P[2][0]));
                if (w0 > eps && w1 > eps && w2 > eps && cov[(size_t)y * W + x] < 255)
                    cov[(size_t)y * W + x]++;
            }
    }
    int mx = 0, nc = 0;
    for (size_t i = 0; i < (size_t)W * H; i++) {
        if (cov[i] > mx) mx = cov[i];
        nc += cov[i] > 0;
    }
    free(cov);
    *n_covered = nc;
    return mx;
}

static void test_uv_atlas(void **state) {
    (void)state;
    const int n = 40;
    const float c[3] = {0.05f, -0.03f, 0.02f};
    float org[3], sp[3];
    float *v = sphere_grid(n, c, 0.6f, org, sp);
    int dims[3] = {n, n, n};
    nrf_mesh m;
    assert_int_equal(nrf_marching_cubes(&m, v, dims, org, sp, 0.0f), NRF_OK);
    free(v);
    assert_int_equal(nrf_mesh_simplify(&m, 1500), NRF_OK);
    nrf_mesh orig = m;
    orig.pos = malloc(12 * (size_t)m.n_verts);
    orig.tri = malloc(12 * (size_t)m.n_tris);
    memcpy(orig.pos, m.pos, 12 * (size_t)m.n_verts);
    memcpy(orig.tri, m.tri, 12 * (size_t)m.n_tris);
    nrf_uv_info ui;
    const int T = 256;
    assert_int_equal(nrf_mesh_uv_atlas(&m, T, 2, &ui), NRF_OK);
    int covered, mx = max_texel_coverage(&m, &covered);
    fprintf(stderr,
            "atlas of a %d-triangle sphere in %dx%d: %d charts, fill %.3f, %.1f texels per unit, "
            "%d -> %d vertices, %d texels covered, at most %d triangles per texel\n",
            m.n_tris, T, T, ui.charts, ui.fill, ui.texels_per_unit, orig.n_verts, m.n_verts,
            covered, mx);
    assert_int_equal(mx, 1); /* no two triangles share a texel */
    assert_int_equal(m.n_tris, orig.n_tris);
    assert_true(ui.charts >= 2 && ui.charts < m.n_tris / 4);
    assert_true(ui.fill > 0.45); /* 0.508 on 2026-12-24 */
    assert_true(covered > T * T / 3);
    /* every triangle is the same triangle, split vertices keep their positions */
    for (int t = 0; t < m.n_tris; t++)
        for (int k = 0; k < 3; k++)
            assert_memory_equal(m.pos + 3 * m.tri[3 * t + k], orig.pos + 3 * orig.tri[3 * t + k],
                                12);
    /* uvs inside the texture, away from its edge by the gutter; texel scale uniform: the uv
     * area of a triangle is its projected area times the scale squared (no more than its area) */
    double uv_area = 0, area = 0;
    for (int i = 0; i < m.n_verts; i++)
        for (int a = 0; a < 2; a++) {
            assert_true(m.uv[2 * i + a] * T >= 2.0f);
            assert_true(m.uv[2 * i + a] * T <= T - 2.0f);
        }
    for (int t = 0; t < m.n_tris; t++) {
        const float *a = m.uv + 2 * m.tri[3 * t], *b = m.uv + 2 * m.tri[3 * t + 1],
                    *cc = m.uv + 2 * m.tri[3 * t + 2];
        double ua = 0.5 * fabs((b[0] - a[0]) * (cc[1] - a[1]) - (b[1] - a[1]) * (cc[0] - a[0]));
        const float *p = m.pos + 3 * m.tri[3 * t], *q = m.pos + 3 * m.tri[3 * t + 1],
                    *r = m.pos + 3 * m.tri[3 * t + 2];
        double e1[3] = {q[0] - p[0], q[1] - p[1], q[2] - p[2]},
               e2[3] = {r[0] - p[0], r[1] - p[1], r[2] - p[2]};
        double x[3] = {e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2],
                       e1[0] * e2[1] - e1[1] * e2[0]};
        double ta = 0.5 * sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2]);
        assert_true(ua * T * T <= ta * ui.texels_per_unit * ui.texels_per_unit * 1.001 + 1e-9);
        uv_area += ua;
        area += ta;
    }
    double ratio = uv_area * T * T / (area * ui.texels_per_unit * ui.texels_per_unit);
    fprintf(stderr, "projected / true area %.3f\n", ratio);
    assert_true(ratio > 0.7); /* charts within 60 degrees of their seed: 0.768 on 2026-12-24 */
    /* the texel map: inside texels land on the surface (the sphere), with outward normals */
    nrf_texel_map tm;
    assert_int_equal(nrf_texel_map_build(&m, 2, &tm), NRF_OK);
    assert_true(tm.n_inside > 0 && tm.n_border > 0);
    double worst = 0, min_dot = 1;
    for (size_t i = 0; i < (size_t)T * T; i++) {
        if (!tm.state[i]) continue;
        const float *p = tm.pos + 3 * i, *nn = tm.normal + 3 * i;
        double d[3] = {p[0] - c[0], p[1] - c[1], p[2] - c[2]};
        double l = sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
        worst = fmax(worst, fabs(l - 0.6));
        min_dot = fmin(min_dot, (d[0] * nn[0] + d[1] * nn[1] + d[2] * nn[2]) / l);
    }
    fprintf(stderr,
            "texel map: %zu inside, %zu border; worst radius error %.4f, min normal.radial %.3f\n",
            tm.n_inside, tm.n_border, worst, min_dot);
    assert_true(worst < 2.0 * sp[0]); /* the simplified sphere's chords */
    assert_true(min_dot > 0.9);
    nrf_texel_map_free(&tm);
    /* bad sizes are refused before anything is built */
    assert_int_equal(nrf_mesh_uv_atlas(&m, 8, 2, NULL), NRF_ERR_ARG);
    free(orig.pos), free(orig.tri);
    nrf_mesh_free(&m);
}

static void test_texture_fill(void **state) {
    (void)state;
    const int W = 37, H = 23;
    float *rgb = malloc(sizeof(float) * 3 * W * H);
    uint8_t *known = calloc(W * H, 1);
    for (int y = 0; y < H; y++)
        for (int x = 0; x < W; x++) {
            size_t i = (size_t)y * W + x;
            known[i] = (x < 10 && y < 10) || (x > 30 && y > 15);
            for (int q = 0; q < 3; q++) rgb[3 * i + q] = known[i] ? (x < 10 ? 0.2f : 0.8f) : -1.0f;
        }
    assert_int_equal(nrf_texture_fill(rgb, known, W, H), NRF_OK);
    for (int y = 0; y < H; y++)
        for (int x = 0; x < W; x++) {
            size_t i = (size_t)y * W + x;
            float v = rgb[3 * i];
            assert_true(v >= 0.2f - 1e-6f && v <= 0.8f + 1e-6f); /* a mix of what is known */
            if (known[i]) assert_true(v == (x < 10 ? 0.2f : 0.8f));
        }
    /* next to each region, its own colour */
    assert_true(fabsf(rgb[3 * (5 * W + 11)] - 0.2f) < 0.05f);
    assert_true(fabsf(rgb[3 * (20 * W + 29)] - 0.8f) < 0.05f);
    free(rgb), free(known);
}

/* A small textured mesh: a simplified sphere with an atlas and a texture of uv colours. */
static void textured_sphere(nrf_mesh *m) {
    const int n = 20;
    const float c[3] = {0, 0, 0};
    float org[3], sp[3];
    float *v = sphere_grid(n, c, 0.5f, org, sp);
    int dims[3] = {n, n, n};
    assert_int_equal(nrf_marching_cubes(m, v, dims, org, sp, 0.0f), NRF_OK);
    free(v);
    assert_int_equal(nrf_mesh_uv_atlas(m, 64, 2, NULL), NRF_OK);
    m->tex = malloc(3 * 64 * 64);
    for (int i = 0; i < 64 * 64; i++)
        m->tex[3 * i] = (uint8_t)(i % 64 * 4), m->tex[3 * i + 1] = (uint8_t)(i / 64 * 4),
                   m->tex[3 * i + 2] = 77;
    m->rgb = malloc(3 * (size_t)m->n_verts);
    for (int i = 0; i < 3 * m->n_verts; i++) m->rgb[i] = (uint8_t)(i * 13);
}

/* glb: header, JSON, the positions (rotated to y up) and uvs read back */
static void check_glb(const char *path, const nrf_mesh *m, const float rot[9]) {
    char *data;
    size_t n;
    assert_int_equal(nrf_read_file(path, 1 << 28, &data, &n), NRF_OK);
    uint32_t h[5];
    memcpy(h, data, 20);
    assert_int_equal(h[0], 0x46546C67u);
    assert_int_equal(h[1], 2);
    assert_int_equal(h[2], n);
    assert_int_equal(h[4], 0x4E4F534Au);
    assert_int_equal(h[3] % 4, 0);
    cJSON *doc = cJSON_ParseWithLength(data + 20, h[3]);
    assert_non_null(doc);
    const uint8_t *bin = (const uint8_t *)data + 28 + h[3];
    cJSON *prim = cJSON_GetArrayItem(
        cJSON_GetObjectItem(cJSON_GetArrayItem(cJSON_GetObjectItem(doc, "meshes"), 0),
                            "primitives"),
        0);
    cJSON *attr = cJSON_GetObjectItem(prim, "attributes");
    cJSON *accs = cJSON_GetObjectItem(doc, "accessors"),
          *views = cJSON_GetObjectItem(doc, "bufferViews");
    int ip = cJSON_GetObjectItem(attr, "POSITION")->valueint,
        iu = cJSON_GetObjectItem(attr, "TEXCOORD_0")->valueint;
    int ii = cJSON_GetObjectItem(prim, "indices")->valueint;
    cJSON *ap = cJSON_GetArrayItem(accs, ip), *au = cJSON_GetArrayItem(accs, iu),
          *ai = cJSON_GetArrayItem(accs, ii);
    assert_int_equal(cJSON_GetObjectItem(ap, "count")->valueint, m->n_verts);
    assert_int_equal(cJSON_GetObjectItem(ai, "count")->valueint, 3 * m->n_tris);
    size_t op = (size_t)cJSON_GetObjectItem(
                    cJSON_GetArrayItem(views, cJSON_GetObjectItem(ap, "bufferView")->valueint),
                    "byteOffset")
                    ->valuedouble;
    size_t ou = (size_t)cJSON_GetObjectItem(
                    cJSON_GetArrayItem(views, cJSON_GetObjectItem(au, "bufferView")->valueint),
                    "byteOffset")
                    ->valuedouble;
    size_t oi = (size_t)cJSON_GetObjectItem(
                    cJSON_GetArrayItem(views, cJSON_GetObjectItem(ai, "bufferView")->valueint),
                    "byteOffset")
                    ->valuedouble;
    for (int v = 0; v < m->n_verts; v++) {
        float p[3], uv[2];
        memcpy(p, bin + op + 12 * (size_t)v, 12);
        memcpy(uv, bin + ou + 8 * (size_t)v, 8);
        for (int a = 0; a < 3; a++) {
            const float *q = m->pos + 3 * v;
            float want = rot[3 * a] * q[0] + rot[3 * a + 1] * q[1] + rot[3 * a + 2] * q[2];
            assert_true(fabsf(p[a] - want) < 1e-6f);
        }
        assert_memory_equal(uv, m->uv + 2 * v, 8);
    }
    for (int i = 0; i < 3 * m->n_tris; i++) {
        uint32_t q;
        memcpy(&q, bin + oi + 4 * (size_t)i, 4);
        assert_int_equal(q, (uint32_t)m->tri[i]);
    }
    /* the unlit material and the embedded PNG */
    cJSON *mat = cJSON_GetArrayItem(cJSON_GetObjectItem(doc, "materials"), 0);
    assert_non_null(
        cJSON_GetObjectItem(cJSON_GetObjectItem(mat, "extensions"), "KHR_materials_unlit"));
    cJSON *img = cJSON_GetArrayItem(cJSON_GetObjectItem(doc, "images"), 0);
    assert_string_equal(cJSON_GetObjectItem(img, "mimeType")->valuestring, "image/png");
    size_t opng = (size_t)cJSON_GetObjectItem(
                      cJSON_GetArrayItem(views, cJSON_GetObjectItem(img, "bufferView")->valueint),
                      "byteOffset")
                      ->valuedouble;
    assert_memory_equal(bin + opng, "\x89PNG", 4);
    cJSON_Delete(doc);
    free(data);
}

static void test_textured_writers(void **state) {
    (void)state;
    nrf_mesh m;
    textured_sphere(&m);
    char path[600], png[600], mtl[600];
    /* PLY: s t and the texture beside it */
    snprintf(path, sizeof path, "%s/t.ply", g_dir);
    assert_int_equal(nrf_mesh_write(&m, path), NRF_OK);
    check_ply(path, &m);
    snprintf(png, sizeof png, "%s/t.png", g_dir);
    nrf_image img;
    assert_int_equal(nrf_image_read(&img, png, 3), NRF_OK);
    assert_int_equal(img.w, 64);
    assert_memory_equal(img.data, m.tex, 3 * 64 * 64);
    nrf_image_free(&img);
    /* OBJ: vt, the material and the texture */
    snprintf(path, sizeof path, "%s/t.obj", g_dir);
    assert_int_equal(nrf_mesh_write(&m, path), NRF_OK);
    check_obj(path, &m);
    snprintf(mtl, sizeof mtl, "%s/t.mtl", g_dir);
    char *txt;
    size_t n;
    assert_int_equal(nrf_read_file(mtl, 1 << 20, &txt, &n), NRF_OK);
    assert_non_null(strstr(txt, "map_Kd t.png"));
    free(txt);
    /* GLB: y up */
    float rot[9];
    nrf_gltf_axes(NULL, rot);
    const float want[9] = {1, 0, 0, 0, 0, 1, 0, -1, 0};
    for (int i = 0; i < 9; i++) assert_true(fabsf(rot[i] - want[i]) < 1e-6f);
    snprintf(path, sizeof path, "%s/t.glb", g_dir);
    assert_int_equal(nrf_mesh_write(&m, path), NRF_OK);
    check_glb(path, &m, rot);
    /* another up: it lands on +y */
    const float up[3] = {0.2f, -0.7f, 0.5f};
    nrf_gltf_axes(up, rot);
    float l = sqrtf(0.04f + 0.49f + 0.25f), y[3];
    for (int a = 0; a < 3; a++)
        y[a] = (rot[3 * a] * up[0] + rot[3 * a + 1] * up[1] + rot[3 * a + 2] * up[2]) / l;
    assert_true(fabsf(y[0]) < 1e-5f && fabsf(y[1] - 1) < 1e-5f && fabsf(y[2]) < 1e-5f);
    assert_int_equal(nrf_mesh_write_gltf(&m, path, 1, up), NRF_OK);
    check_glb(path, &m, rot);
    /* .gltf: JSON naming t2.bin and t2.png */
    snprintf(path, sizeof path, "%s/t2.gltf", g_dir);
    assert_int_equal(nrf_mesh_write(&m, path), NRF_OK);
    assert_int_equal(nrf_read_file(path, 1 << 20, &txt, &n), NRF_OK);
    assert_non_null(strstr(txt, "\"uri\":\"t2.bin\""));
    assert_non_null(strstr(txt, "\"uri\":\"t2.png\""));
    free(txt);
    snprintf(png, sizeof png, "%s/t2.png", g_dir);
    assert_true(nrf_file_exists(png));
    /* an unwritable folder: an error naming the file, nothing left */
    snprintf(path, sizeof path, "%s/no/such/dir/t.glb", g_dir);
    assert_int_equal(nrf_mesh_write(&m, path), NRF_ERR_IO);
    assert_non_null(strstr(nrf_last_error(), "t.glb"));
    nrf_mesh_free(&m);
}

/* Sparse points raised from their projections, and their box. */
static void test_sparse_box(void **state) {
    (void)state;
    enum { NV = 3, NP = 40 };
    nrf_dataset ds;
    memset(&ds, 0, sizeof ds);
    nrf_camera cams[NV];
    for (int k = 0; k < NV; k++) look_at_cam(&cams[k], 1.1f * k, 0.3f, 4.0f, 64, 70.0f);
    float pts[NP][3];
    nrf_rng rng;
    nrf_rng_init(&rng, 5, 1);
    for (int i = 0; i < NP; i++)
        for (int a = 0; a < 3; a++) pts[i][a] = nrf_rng_f32(&rng) - 0.5f + (a == 2 ? 0.3f : 0.0f);
    size_t off[NV + 1] = {0};
    float *kp = malloc(sizeof(float) * 3 * NV * NP);
    size_t j = 0;
    for (int k = 0; k < NV; k++) {
        for (int i = 0; i < NP; i++) {
            float x, y;
            assert_true(nrf_camera_project(&cams[k], pts[i], &x, &y));
            const float *c = cams[k].c2w;
            float d[3] = {pts[i][0] - c[3], pts[i][1] - c[7], pts[i][2] - c[11]};
            kp[3 * j] = x, kp[3 * j + 1] = y;
            kp[3 * j + 2] = sqrtf(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
            j++;
        }
        off[k + 1] = j;
    }
    ds.n = NV, ds.cams = cams, ds.kp = kp, ds.kp_off = off;
    float *got;
    size_t n;
    assert_int_equal(nrf_dataset_sparse_points(&ds, &got, &n), NRF_OK);
    assert_int_equal(n, NV * NP);
    double err = 0;
    for (size_t i = 0; i < n; i++)
        for (int a = 0; a < 3; a++) err = fmax(err, fabs(got[3 * i + a] - pts[i % NP][a]));
    fprintf(stderr, "sparse points raised back: worst error %.2g\n", err);
    assert_true(err < 1e-4);
    float box[6];
    assert_int_equal(nrf_points_box(got, n, 0.0f, 0.0f, box), NRF_OK);
    for (int a = 0; a < 3; a++) {
        float lo = 1e9f, hi = -1e9f;
        for (int i = 0; i < NP; i++) lo = fminf(lo, pts[i][a]), hi = fmaxf(hi, pts[i][a]);
        assert_true(fabsf(box[a] - lo) < 1e-4f && fabsf(box[a + 3] - hi) < 1e-4f);
    }
    /* an outlier moves the full box, not the quantile one */
    got[0] = 50.0f;
    float qb[6];
    assert_int_equal(nrf_points_box(got, n, 0.02f, 0.0f, qb), NRF_OK);
    assert_true(qb[3] < 1.0f);
    assert_int_equal(nrf_points_box(got, 10, 0.02f, 0.0f, qb), NRF_ERR_STATE);
    free(got);
    free(kp);
}

/* ---- silhouettes ---- */

/* Fills mask [cam->h][cam->w] (1 = covered) with the mesh's triangles projected by the
 * project's pinhole convention (distortion ignored): camera looks down -z, pixel = (fx x/(-z) + cx,
 * -fy y/(-z) + cy); a pixel is covered when its centre lies in a projected triangle. Triangles with
 * a vertex behind the camera are skipped. */
static void raster_mesh(const nrf_mesh *m, const nrf_camera *cam, uint8_t *mask) {
    memset(mask, 0, (size_t)cam->w * cam->h);
    const float *M = cam->c2w;
    float *px = malloc(sizeof(float) * 2 * (size_t)m->n_verts);
    uint8_t *front = malloc((size_t)m->n_verts);
    for (int v = 0; v < m->n_verts; v++) {
        const float *p = m->pos + 3 * v;
        float d[3] = {p[0] - M[3], p[1] - M[7], p[2] - M[11]};
        /* camera coordinates: R^T d (columns of R are the camera axes) */
        float x = M[0] * d[0] + M[4] * d[1] + M[8] * d[2];
        float y = M[1] * d[0] + M[5] * d[1] + M[9] * d[2];
        float z = M[2] * d[0] + M[6] * d[1] + M[10] * d[2];
        front[v] = z < -1e-6f;
        px[2 * v] = cam->fx * x / -z + cam->cx;
        px[2 * v + 1] = -cam->fy * y / -z + cam->cy;
    }
    for (int t = 0; t < m->n_tris; t++) {
        const int32_t *q = m->tri + 3 * t;
        if (!front[q[0]] || !front[q[1]] || !front[q[2]]) continue;
        float ax = px[2 * q[0]], ay = px[2 * q[0] + 1], bx = px[2 * q[1]], by = px[2 * q[1] + 1],
              cx = px[2 * q[2]], cy = px[2 * q[2] + 1];
        float area = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax);
        if (area == 0) continue;
        int x0 = (int)floorf(fminf(ax, fminf(bx, cx))), x1 = (int)ceilf(fmaxf(ax, fmaxf(bx, cx)));
        int y0 = (int)floorf(fminf(ay, fminf(by, cy))), y1 = (int)ceilf(fmaxf(ay, fmaxf(by, cy)));
        if (x0 < 0) x0 = 0;
        if (y0 < 0) y0 = 0;
        if (x1 > cam->w - 1) x1 = cam->w - 1;
        if (y1 > cam->h - 1) y1 = cam->h - 1;
        float sgn = area > 0 ? 1.0f : -1.0f;
        for (int y = y0; y <= y1; y++)
            for (int x = x0; x <= x1; x++) {
                float sx = x + 0.5f, sy = y + 0.5f;
                float w0 = sgn * ((bx - ax) * (sy - ay) - (by - ay) * (sx - ax));
                float w1 = sgn * ((cx - bx) * (sy - by) - (cy - by) * (sx - bx));
                float w2 = sgn * ((ax - cx) * (sy - cy) - (ay - cy) * (sx - cx));
                if (w0 >= 0 && w1 >= 0 && w2 >= 0) mask[(size_t)y * cam->w + x] = 1;
            }
    }
    free(px);
    free(front);
}

static double mask_iou(const uint8_t *a, const uint8_t *b, size_t n) {
    size_t inter = 0, uni = 0;
    for (size_t i = 0; i < n; i++) {
        inter += a[i] && b[i];
        uni += a[i] || b[i];
    }
    return uni ? (double)inter / (double)uni : 1.0;
}

/* Mean IoU over the cameras between the mesh's silhouettes and masks[k] ([h][w] each); the
 * per-view values go to iou (may be NULL). */
static double silhouette_iou(const nrf_mesh *m, const nrf_camera *cams, int n_cams,
                             uint8_t *const *masks, double *iou) {
    double sum = 0;
    for (int k = 0; k < n_cams; k++) {
        size_t np = (size_t)cams[k].w * cams[k].h;
        uint8_t *r = malloc(np);
        raster_mesh(m, &cams[k], r);
        double v = mask_iou(r, masks[k], np);
        if (iou) iou[k] = v;
        sum += v;
        free(r);
    }
    return sum / n_cams;
}

static void look_at_cam(nrf_camera *cam, float az, float el, float radius, int w, float focal) {
    float eye[3] = {radius * cosf(el) * cosf(az), radius * cosf(el) * sinf(az), radius * sinf(el)};
    float target[3] = {0, 0, 0}, up[3] = {0, 0, 1};
    memset(cam, 0, sizeof *cam);
    nrf_camera_look_at(cam, eye, target, up);
    cam->fx = cam->fy = focal;
    cam->cx = cam->cy = 0.5f * w;
    cam->w = cam->h = w;
}

static void test_sphere_silhouette(void **state) {
    (void)state;
    const int n = 40, W = 96;
    const float c[3] = {0.1f, -0.05f, 0.08f}, r = 0.55f;
    float org[3], sp[3];
    float *v = sphere_grid(n, c, r, org, sp);
    int dims[3] = {n, n, n};
    nrf_mesh m;
    assert_int_equal(nrf_marching_cubes(&m, v, dims, org, sp, 0.0f), NRF_OK);
    free(v);
    enum { NC = 5 };
    nrf_camera cams[NC];
    uint8_t *masks[NC];
    for (int k = 0; k < NC; k++) {
        look_at_cam(&cams[k], 1.3f * k, -0.6f + 0.35f * k, 3.0f, W, 110.0f);
        masks[k] = malloc(W * W);
        for (int y = 0; y < W; y++)
            for (int x = 0; x < W; x++) {
                float o[3], d[3];
                nrf_camera_ray(&cams[k], x + 0.5f, y + 0.5f, o, d);
                float oc[3] = {o[0] - c[0], o[1] - c[1], o[2] - c[2]};
                float b = d[0] * oc[0] + d[1] * oc[1] + d[2] * oc[2];
                float cc = oc[0] * oc[0] + oc[1] * oc[1] + oc[2] * oc[2] - r * r;
                masks[k][y * W + x] = b * b - cc >= 0 && -b - sqrtf(b * b - cc) > 0;
            }
    }
    double iou[NC];
    double mean = silhouette_iou(&m, cams, NC, masks, iou);
    fprintf(stderr, "sphere silhouettes: mean IoU %.4f (", mean);
    for (int k = 0; k < NC; k++) fprintf(stderr, "%s%.4f", k ? " " : "", iou[k]);
    fprintf(stderr, ")\n");
    for (int k = 0; k < NC; k++) assert_true(iou[k] >= 0.99); /* 0.9943 the worst view today */
    /* the rasteriser is not trivially agreeing: a shifted sphere scores clearly lower */
    for (int i = 0; i < m.n_verts; i++) m.pos[3 * i] += 0.25f;
    double shifted = silhouette_iou(&m, cams, NC, masks, NULL);
    fprintf(stderr, "shifted by 0.25: mean IoU %.4f\n", shifted);
    assert_true(shifted < 0.7); /* 0.637 */
    for (int k = 0; k < NC; k++) free(masks[k]);
    nrf_mesh_free(&m);
}

/* Alpha masks (alpha > 0.5) of a dataset's images. */
static uint8_t **alpha_masks(const nrf_dataset *ds, int n) {
    uint8_t **masks = calloc((size_t)n, sizeof(uint8_t *));
    for (int k = 0; k < n; k++) {
        size_t np = (size_t)ds->cams[k].w * ds->cams[k].h;
        masks[k] = malloc(np);
        const uint8_t *p = ds->pixels + ds->offset[k];
        for (size_t i = 0; i < np; i++) masks[k][i] = p[4 * i + 3] > 127;
    }
    return masks;
}

static void free_masks(uint8_t **masks, int n) {
    for (int k = 0; k < n; k++) free(masks[k]);
    free(masks);
}

/* The lego model under test: NRF_LEGO_MODEL when set (e.g. a 300 s or 1800 s model), else one
 * trained here by `nerfc train` on lego_400 at 100x100 for LEGO_STEPS steps with the default field
 * (about 40 s on two cores). */
#define LEGO_STEPS 300
static const char *lego_model(const char *shared, char *buf, size_t n) {
    const char *given = getenv("NRF_LEGO_MODEL");
    if (given && *given) {
        if (!nrf_file_exists(given)) fail_msg("NRF_LEGO_MODEL=%s: no such file", given);
        return given;
    }
    const char *nerfc = getenv("NRF_NERFC");
    if (!nerfc || !*nerfc || access(nerfc, X_OK) != 0)
        fail_msg("NRF_NERFC does not name the nerfc program (ctest sets it)");
    char cmd[4096];
    /* passive waiting: OpenMP threads that spin at barriers make a busy machine several times
     * slower (about 40 s instead of 160 s under a load of 7 on two cores) */
    snprintf(cmd, sizeof cmd,
             "OMP_WAIT_POLICY=passive '%s' train --data '%s/lego_400' --downscale 4 --steps %d "
             "--batch-samples 65536 --threads 2 --seed 1 --quiet --out '%s/lego' "
             "2>'%s/lego_train.log'",
             nerfc, shared, LEGO_STEPS, g_dir, g_dir);
    double t0 = nrf_now();
    if (system(cmd) != 0) fail_msg("%s failed (log in %s/lego_train.log)", cmd, g_dir);
    fprintf(stderr, "lego: trained %d steps at 100x100 in %.1fs\n", LEGO_STEPS, nrf_now() - t0);
    snprintf(buf, n, "%s/lego/model.nrf", g_dir);
    return buf;
}

static void test_lego_silhouette(void **state) {
    (void)state;
    const char *shared = getenv("NRF_SHARED_DATA");
    char data[1024], own[600];
    snprintf(data, sizeof data, "%s/lego_400/transforms_test.json", shared ? shared : "");
    if (!shared || !*shared || !nrf_file_exists(data))
        NRF_SKIP("lego silhouettes: %s not found (set NRF_SHARED_DATA to the folder of lego_400)",
                 data);
    const char *model = lego_model(shared, own, sizeof own);
    snprintf(data, sizeof data, "%s/lego_400", shared);
    nrf_dataset ds;
    nrf_load_opts lo;
    nrf_load_opts_default(&lo);
    lo.split = "test";
    lo.limit = 10;
    assert_int_equal(nrf_dataset_load_blender(&ds, data, &lo), NRF_OK);
    nrf_model m;
    assert_int_equal(nrf_model_load(&m, model, 256, 0), NRF_OK);
    nrf_mesh_opts mo;
    nrf_mesh_opts_default(&mo);
    mo.resolution = model == own ? 192 : 256;
    mo.colors = 0;
    mo.progress = 0;
    nrf_mesh mesh;
    nrf_mesh_info info;
    double t0 = nrf_now();
    assert_int_equal(nrf_export_mesh(&m, &mo, &mesh, &info), NRF_OK);
    double secs = nrf_now() - t0;
    uint8_t **masks = alpha_masks(&ds, ds.n);
    double iou[10];
    double mean = silhouette_iou(&mesh, ds.cams, ds.n, masks, iou);
    fprintf(stderr,
            "lego (%s): %d vertices, %d triangles at threshold %g in %.1fs; IoU mean %.4f (", model,
            mesh.n_verts, mesh.n_tris, info.threshold, secs, mean);
    for (int k = 0; k < ds.n; k++) fprintf(stderr, "%s%.3f", k ? " " : "", iou[k]);
    fprintf(stderr, ")\n");
    /* The model trained here reaches 0.967 mean, 0.964 the worst view (192^3; 300 s and 1800 s
     * models 0.995, BENCHMARKS.md); a 150-step model scores 0.920. */
    assert_true(mean >= 0.96);
    for (int k = 0; k < ds.n; k++) assert_true(iou[k] >= 0.955);
    free_masks(masks, ds.n);
    nrf_mesh_free(&mesh);
    nrf_model_free(&m);
    nrf_dataset_free(&ds);
}

/* Floors of the demo-scene exports, just under the figures of 2026-12-24: textured mesh against
 * the model's renders 22.35 dB (a texture moved 24 texels: 12.4 and 17.7 in two runs), against the
 * test images 18.23 dB; TSDF silhouettes IoU 0.857. */
#define TEXTURED_VS_MODEL_DB 21.5
#define TEXTURED_VS_GT_DB 17.5
#define TSDF_IOU 0.84

/* The textured mesh rasterised on the CPU at view k of ds (nearest triangle, perspective-
 * correct uv, bilinear texture, white where no triangle): PSNR against the model's render of
 * the view and against the image (both on white), and the silhouette IoU against its alpha. */
static void textured_vs_model(nrf_model *m, const nrf_mesh *mesh, const nrf_dataset *ds, int k,
                              double *p_model, double *p_gt, double *iou) {
    const nrf_camera *cam = &ds->cams[k];
    int W = cam->w, H = cam->h;
    size_t np = (size_t)W * H;
    float *zb = malloc(sizeof(float) * np), *img = malloc(sizeof(float) * 3 * np);
    float *ro = malloc(sizeof(float) * 3 * np), *rd = malloc(sizeof(float) * 3 * np);
    float *ref = malloc(sizeof(float) * 3 * np);
    uint8_t *hit = calloc(np, 1);
    for (size_t i = 0; i < np; i++)
        zb[i] = INFINITY, img[3 * i] = img[3 * i + 1] = img[3 * i + 2] = 1;
    const float *M = cam->c2w;
    for (int t = 0; t < mesh->n_tris; t++) {
        float px[3][2], iz[3], uv[3][2];
        int ok = 1;
        for (int j = 0; j < 3; j++) {
            int v = mesh->tri[3 * t + j];
            const float *p = mesh->pos + 3 * v;
            float d[3] = {p[0] - M[3], p[1] - M[7], p[2] - M[11]};
            float x = M[0] * d[0] + M[4] * d[1] + M[8] * d[2];
            float y = M[1] * d[0] + M[5] * d[1] + M[9] * d[2];
            float z = -(M[2] * d[0] + M[6] * d[1] + M[10] * d[2]);
            if (z <= 1e-4f) ok = 0;
            px[j][0] = cam->fx * x / z + cam->cx, px[j][1] = -cam->fy * y / z + cam->cy;
            iz[j] = 1.0f / z;
            uv[j][0] = mesh->uv[2 * v], uv[j][1] = mesh->uv[2 * v + 1];
        }
        if (!ok) continue;
        float area = (px[1][0] - px[0][0]) * (px[2][1] - px[0][1]) -
                     (px[1][1] - px[0][1]) * (px[2][0] - px[0][0]);
        if (fabsf(area) < 1e-12f) continue;
        int x0 = (int)fmaxf(0, floorf(fminf(px[0][0], fminf(px[1][0], px[2][0])))),
            x1 = (int)fminf(W - 1, ceilf(fmaxf(px[0][0], fmaxf(px[1][0], px[2][0])))),
            y0 = (int)fmaxf(0, floorf(fminf(px[0][1], fminf(px[1][1], px[2][1])))),
            y1 = (int)fminf(H - 1, ceilf(fmaxf(px[0][1], fmaxf(px[1][1], px[2][1]))));
        for (int y = y0; y <= y1; y++)
            for (int x = x0; x <= x1; x++) {
                float sx = x + 0.5f, sy = y + 0.5f;
                float b1 = ((sx - px[0][0]) * (px[2][1] - px[0][1]) -
                            (sy - px[0][1]) * (px[2][0] - px[0][0])) /
                           area;
                float b2 = ((px[1][0] - px[0][0]) * (sy - px[0][1]) -
                            (px[1][1] - px[0][1]) * (sx - px[0][0])) /
                           area;
                float b0 = 1 - b1 - b2;
                if (b0 < 0 || b1 < 0 || b2 < 0) continue;
                float w0 = b0 * iz[0], w1 = b1 * iz[1], w2 = b2 * iz[2], izp = w0 + w1 + w2;
                size_t i = (size_t)y * W + x;
                if (1.0f / izp >= zb[i]) continue;
                zb[i] = 1.0f / izp;
                hit[i] = 1;
                float u =
                    (w0 * uv[0][0] + w1 * uv[1][0] + w2 * uv[2][0]) / izp * mesh->tex_w - 0.5f;
                float v =
                    (w0 * uv[0][1] + w1 * uv[1][1] + w2 * uv[2][1]) / izp * mesh->tex_h - 0.5f;
                int u0 = (int)floorf(u), v0 = (int)floorf(v);
                float fu = u - u0, fv = v - v0;
                for (int q = 0; q < 3; q++) {
                    float acc = 0;
                    for (int dv = 0; dv < 2; dv++)
                        for (int du = 0; du < 2; du++) {
                            int uu = u0 + du < 0              ? 0
                                     : u0 + du >= mesh->tex_w ? mesh->tex_w - 1
                                                              : u0 + du;
                            int vv = v0 + dv < 0              ? 0
                                     : v0 + dv >= mesh->tex_h ? mesh->tex_h - 1
                                                              : v0 + dv;
                            acc += (du ? fu : 1 - fu) * (dv ? fv : 1 - fv) *
                                   mesh->tex[3 * ((size_t)vv * mesh->tex_w + uu) + q] / 255.0f;
                        }
                    img[3 * i + q] = acc;
                }
            }
    }
    for (int y = 0; y < H; y++)
        for (int x = 0; x < W; x++)
            nrf_camera_ray(cam, x + 0.5f, y + 0.5f, ro + 3 * ((size_t)y * W + x),
                           rd + 3 * ((size_t)y * W + x));
    const float white[3] = {1, 1, 1};
    assert_int_equal(nrf_model_render(m, (int)np, ro, rd, white, ref, NULL, NULL), NRF_OK);
    double se_m = 0, se_g = 0;
    size_t inter = 0, uni = 0;
    for (size_t i = 0; i < np; i++) {
        const uint8_t *g = ds->pixels + ds->offset[k] + 4 * i;
        float a = g[3] / 255.0f;
        for (int q = 0; q < 3; q++) {
            double gt = g[q] / 255.0 + (1 - a); /* premultiplied on white */
            se_m += (img[3 * i + q] - ref[3 * i + q]) * (img[3 * i + q] - ref[3 * i + q]);
            se_g += (img[3 * i + q] - gt) * (img[3 * i + q] - gt);
        }
        inter += hit[i] && a > 0.5f;
        uni += hit[i] || a > 0.5f;
    }
    *p_model = 10 * log10(3.0 * np / se_m);
    *p_gt = 10 * log10(3.0 * np / se_g);
    *iou = uni ? (double)inter / uni : 1;
    free(zb), free(img), free(ro), free(rd), free(ref), free(hit);
}

/* A few seconds of ngp training on the built-in scene, then mesh and point export through the
 * library, written and read back. */
static void test_demo_export(void **state) {
    (void)state;
    omp_set_num_threads(2);
    char data[512], run[512], path[600];
    snprintf(data, sizeof data, "%s/data", g_dir);
    snprintf(run, sizeof run, "%s/run", g_dir);
    nrf_synth_opts so;
    nrf_synth_opts_default(&so);
    so.width = so.height = 32;
    so.n_train = 30;
    so.n_val = 0;
    so.n_test = 6;
    assert_int_equal(nrf_mkdirs(data), NRF_OK);
    assert_int_equal(nrf_synth_write(data, &so), NRF_OK);
    nrf_dataset tr, te;
    nrf_load_opts lo;
    nrf_load_opts_default(&lo);
    assert_int_equal(nrf_dataset_load_blender(&tr, data, &lo), NRF_OK);
    lo.split = "test";
    assert_int_equal(nrf_dataset_load_blender(&te, data, &lo), NRF_OK);
    nrf_config c;
    nrf_config_default(&c, "ngp");
    c.levels = 8;
    c.log2_table = 14;
    c.finest_res = 128;
    c.target_samples = 1 << 14;
    c.rays_per_batch = 512;
    c.grid_res = 64;
    c.steps = 150;
    c.seed = 3;
    nrf_model tm;
    assert_int_equal(
        nrf_model_create(&tm, &c, NRF_GEOM(tr.near, tr.far, tr.aabb, 1 << 14, 2 * c.target_samples),
                         1),
        NRF_OK);
    nrf_model_init_params(&tm, c.seed);
    nrf_train_job job;
    memset(&job, 0, sizeof job);
    job.t_start = nrf_now();
    job.out_dir = run;
    job.quiet = 1;
    assert_int_equal(nrf_train_run(&tm, &tr, &job), NRF_OK);
    nrf_model_free(&tm);
    nrf_model m;
    snprintf(path, sizeof path, "%s/model.nrf", run);
    assert_int_equal(nrf_model_load(&m, path, 256, 0), NRF_OK);

    nrf_mesh_opts mo;
    nrf_mesh_opts_default(&mo);
    mo.resolution = 96;
    mo.progress = 0;
    /* the plain surface first: every triangle of marching cubes (the hidden ones too, which
     * keeps it closed), vertex colours */
    mo.faces = 0;
    mo.drop_hidden = 0;
    mo.min_component = 0;
    mo.texture_size = 0;
    nrf_mesh mesh;
    nrf_mesh_info info;
    nrf_status st = nrf_export_mesh(&m, &mo, &mesh, &info);
    if (st != NRF_OK) fprintf(stderr, "export: %s\n", nrf_last_error());
    assert_int_equal(st, NRF_OK);
    assert_true(mesh.n_tris > 500);
    assert_non_null(mesh.rgb);
    assert_int_equal(count_bad_edges(&mesh), 0); /* closed, even against the box */
    assert_true(signed_volume(&mesh) > 0);
    for (int i = 0; i < mesh.n_verts; i++) {
        const float *p = mesh.pos + 3 * i, *nn = mesh.normal + 3 * i;
        for (int a = 0; a < 3; a++) {
            assert_true(p[a] >= m.aabb[a] - 1e-4f && p[a] <= m.aabb[a + 3] + 1e-4f);
        }
        assert_true(fabsf(nn[0] * nn[0] + nn[1] * nn[1] + nn[2] * nn[2] - 1.0f) < 1e-3f);
    }
    uint8_t **masks = alpha_masks(&te, te.n);
    double iou[6];
    double mean = silhouette_iou(&mesh, te.cams, te.n, masks, iou);
    fprintf(stderr,
            "demo scene after %lld steps: %d vertices, %d triangles, threshold %g (calibrated %d, "
            "agreement %.3f over %d opaque rays), silhouette IoU %.3f\n",
            (long long)job.steps_done, mesh.n_verts, mesh.n_tris, info.threshold, info.calibrated,
            info.calib_iou, info.calib_opaque, mean);
    assert_true(info.calibrated);
    assert_true(info.calib_iou > 0.95); /* 0.967 today */
    assert_true(mean > 0.92);           /* 0.938 today (seed 3, 150 steps) */
    free_masks(masks, te.n);
    char ply[600], obj[600];
    snprintf(ply, sizeof ply, "%s/demo.ply", g_dir);
    snprintf(obj, sizeof obj, "%s/demo.obj", g_dir);
    assert_int_equal(nrf_mesh_write(&mesh, ply), NRF_OK);
    check_ply(ply, &mesh);
    assert_int_equal(nrf_mesh_write(&mesh, obj), NRF_OK);
    check_obj(obj, &mesh);
    /* a bbox holding nothing: an error that names the threshold */
    mo.use_bbox = 1;
    float far_box[6] = {5, 5, 5, 6, 6, 6};
    memcpy(mo.bbox, far_box, sizeof far_box);
    nrf_mesh none;
    mo.threshold = 1e6f;
    assert_int_equal(nrf_export_mesh(&m, &mo, &none, NULL), NRF_ERR_STATE);
    assert_non_null(strstr(nrf_last_error(), "threshold"));
    nrf_mesh_free(&mesh);

    /* the whole export: simplified, textured from the training views; the textured mesh seen
     * from the test cameras against the model's own renders and the test images */
    nrf_mesh_opts_default(&mo);
    mo.resolution = 96;
    mo.progress = 0;
    mo.faces = 6000;
    mo.texture_size = 256;
    mo.cams = tr.cams, mo.n_cams = tr.n;
    nrf_mesh tex;
    assert_int_equal(nrf_export_mesh(&m, &mo, &tex, &info), NRF_OK);
    assert_true(tex.n_tris <= 6000);
    assert_non_null(tex.uv);
    assert_non_null(tex.tex);
    assert_int_equal(tex.tex_w, 256);
    double p_model = 0, p_gt = 0, iou_t = 0;
    for (int k = 0; k < te.n; k++) {
        double pm, pg, io;
        textured_vs_model(&m, &tex, &te, k, &pm, &pg, &io);
        p_model += pm / te.n, p_gt += pg / te.n, iou_t += io / te.n;
    }
    fprintf(stderr,
            "textured: %d triangles (of %d), %d charts, fill %.2f, %.1f%% of texels unseen; test "
            "views: PSNR %.2f dB against the model's renders, %.2f against the images, IoU %.3f\n",
            tex.n_tris, info.mc_tris, info.charts, info.atlas_fill, 100 * info.tex_unseen, p_model,
            p_gt, iou_t);
    assert_true(p_model > TEXTURED_VS_MODEL_DB);
    assert_true(p_gt > TEXTURED_VS_GT_DB);
    assert_true(iou_t > 0.9);
    /* a texture that does not follow the surface scores clearly lower: the check sees it */
    size_t tn = 3 * (size_t)tex.tex_w * tex.tex_h;
    uint8_t *moved = malloc(tn);
    for (size_t i = 0; i < tn; i++)
        moved[i] = tex.tex[(i + 3 * 24 * (size_t)tex.tex_w + 3 * 9) % tn];
    memcpy(tex.tex, moved, tn); /* 24 rows and 9 columns off */
    free(moved);
    double p_bad = 0, dummy1, dummy2;
    for (int k = 0; k < te.n; k++) {
        double pm;
        textured_vs_model(&m, &tex, &te, k, &pm, &dummy1, &dummy2);
        p_bad += pm / te.n;
    }
    fprintf(stderr, "texture scrambled: %.2f dB\n", p_bad);
    assert_true(p_bad < p_model - 3.0);
    nrf_mesh_free(&tex);

    /* TSDF fusion of the training views' depth: the same silhouettes */
    nrf_mesh_opts_default(&mo);
    mo.method = NRF_MESH_TSDF;
    mo.resolution = 96;
    mo.progress = 0;
    mo.colors = 0;
    mo.cams = tr.cams, mo.n_cams = tr.n;
    nrf_mesh ts;
    assert_int_equal(nrf_export_mesh(&m, &mo, &ts, &info), NRF_OK);
    uint8_t **tmasks = alpha_masks(&te, te.n);
    double iou_ts = silhouette_iou(&ts, te.cams, te.n, tmasks, NULL);
    free_masks(tmasks, te.n);
    fprintf(stderr, "TSDF: %d triangles, silhouette IoU %.3f\n", ts.n_tris, iou_ts);
    assert_int_equal(info.method, NRF_MESH_TSDF);
    assert_true(iou_ts > TSDF_IOU);
    nrf_mesh_free(&ts);

    /* points from the training cameras: on the surface, i.e. where the density is high */
    nrf_points_opts po;
    nrf_points_opts_default(&po);
    po.max_points = 3000;
    po.progress = 0;
    nrf_mesh pts;
    assert_int_equal(nrf_export_points(&m, tr.cams, 10, &po, &pts), NRF_OK);
    assert_int_equal(pts.n_verts, 3000);
    assert_null(pts.tri);
    float *sig = malloc(sizeof(float) * pts.n_verts);
    assert_int_equal(nrf_model_density(&m, pts.n_verts, pts.pos, sig, 0), NRF_OK);
    int dense = 0;
    for (int i = 0; i < pts.n_verts; i++) dense += sig[i] > 1.0f;
    fprintf(stderr, "points: %d of %d where sigma > 1\n", dense, pts.n_verts);
    assert_true(dense > pts.n_verts * 9 / 10); /* 2912 of 3000 today */
    free(sig);
    nrf_mesh_free(&pts);
    /* normals of the points one camera sees mostly face it (a sign error gives the complement;
     * this blurry model scores about 0.6, lego_400 at 31 dB about 0.9) */
    assert_int_equal(nrf_export_points(&m, tr.cams, 1, &po, &pts), NRF_OK);
    int facing = 0;
    const float *M = tr.cams[0].c2w;
    for (int i = 0; i < pts.n_verts; i++) {
        const float *p = pts.pos + 3 * i, *nn = pts.normal + 3 * i;
        facing += (M[3] - p[0]) * nn[0] + (M[7] - p[1]) * nn[1] + (M[11] - p[2]) * nn[2] > 0;
    }
    fprintf(stderr, "points: %d of %d normals face the camera\n", facing, pts.n_verts);
    assert_true(facing > pts.n_verts * 55 / 100); /* 176 of 298 (0.59) today */
    assert_int_equal(nrf_mesh_write_ply(&pts, ply), NRF_OK);
    check_ply(ply, &pts);
    nrf_mesh_free(&pts);
    /* orbit cameras */
    po.orbit_views = 3;
    po.orbit_w = po.orbit_h = 24;
    assert_int_equal(nrf_export_points(&m, NULL, 0, &po, &pts), NRF_OK);
    assert_true(pts.n_verts > 100);
    nrf_mesh_free(&pts);
    nrf_model_free(&m);
    nrf_dataset_free(&tr);
    nrf_dataset_free(&te);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_sphere),
        cmocka_unit_test(test_noise_closed),
        cmocka_unit_test(test_writers),
        cmocka_unit_test(test_components_simplify),
        cmocka_unit_test(test_uv_atlas),
        cmocka_unit_test(test_texture_fill),
        cmocka_unit_test(test_textured_writers),
        cmocka_unit_test(test_sparse_box),
        cmocka_unit_test(test_sphere_silhouette),
        cmocka_unit_test(test_demo_export),
        cmocka_unit_test(test_lego_silhouette),
    };
    return nrf_run_tests(tests, setup, teardown);
}
