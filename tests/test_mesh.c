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
#include "export/mesh.h"
#include "export/points.h"
#include "model/view.h"
#include "scene/synth.h"
#include "train/train.h"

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
    int n_verts, n_faces, has_normal, has_rgb;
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
            const char *want[] = {"x\n", "y\n", "z\n", "nx\n", "ny\n", "nz\n"};
            if (props >= 6 || strcmp(line + 15, want[props])) return -1;
            if (props == 5) h->has_normal = 1;
            props++;
        } else if (in_vertex && !strncmp(line, "property uchar ", 15)) {
            h->has_rgb++;
        } else if (!in_vertex && !strcmp(line, "property list uchar int vertex_indices\n")) {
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
    for (int v = 0; v < m->n_verts; v++) {
        float p[6];
        uint8_t c[3];
        assert_int_equal(fread(p, 4, m->normal ? 6 : 3, f), m->normal ? 6 : 3);
        assert_memory_equal(p, m->pos + 3 * v, 12);
        if (m->normal) assert_memory_equal(p + 3, m->normal + 3 * v, 12);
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
    int nv = 0, nn = 0, nf = 0;
    double max_err = 0;
    while (fgets(line, sizeof line, f)) {
        float x, y, z, r, g, b;
        int a[6];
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
    uint8_t **masks = malloc(sizeof(uint8_t *) * n);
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
        cmocka_unit_test(test_sphere),      cmocka_unit_test(test_noise_closed),
        cmocka_unit_test(test_writers),     cmocka_unit_test(test_sphere_silhouette),
        cmocka_unit_test(test_demo_export), cmocka_unit_test(test_lego_silhouette),
    };
    return nrf_run_tests(tests, setup, teardown);
}
