#include "scene/synth.h"

#include "core/fs.h"
#include "core/rng.h"
#include "io/image.h"

#include <cjson/cJSON.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

/* ---------------------------------------------------------------- scene description */

#define GROUND_Z (-0.5f)
#define GROUND_R 1.2f
#define GROUND_CHECK 0.2f /* checker square side */
#define GROUND_RIM 1.08f  /* rim band from this radius out */

#define SPH_X (-0.4f)
#define SPH_Y (-0.45f)
#define SPH_Z (-0.05f)
#define SPH_R 0.45f

#define BOX_X0 0.22f
#define BOX_X1 0.78f
#define BOX_Y0 (-0.58f)
#define BOX_Y1 (-0.02f)
#define BOX_Z0 GROUND_Z
#define BOX_Z1 0.15f
#define BOX_STRIPE 0.24f /* period of the diagonal stripes */

#define CYL_X 0.35f
#define CYL_Y 0.5f
#define CYL_R 0.28f
#define CYL_Z0 GROUND_Z
#define CYL_Z1 0.45f
#define CYL_BAND 0.16f /* period of the bands */

#define CONE_X (-0.55f)
#define CONE_Y 0.45f
#define CONE_R 0.3f      /* base radius */
#define CONE_Z0 GROUND_Z /* base */
#define CONE_ZA 0.3f     /* apex */

/* the removable object (nrf_synth_opts.extra_object): a banded column between the others */
#define OBJ_X 0.0f
#define OBJ_Y 0.1f
#define OBJ_R 0.22f
#define OBJ_Z0 GROUND_Z
#define OBJ_Z1 0.95f
#define OBJ_BAND 0.2f
#define DEPTH_UNIT 1e-4 /* metres per step of the 16-bit depth maps */

#define AMBIENT 0.3f
#define DIFFUSE 0.7f
#define SPEC 0.04f
#define SPEC_EXP 40.0f

#define TWO_PI 6.28318530717958647692f
#define PI_F 3.14159265358979323846f

enum { M_NONE = 0, M_GROUND, M_SPHERE, M_BOX, M_CYL_SIDE, M_CYL_CAP, M_CONE, M_CONE_BASE, M_OBJ };

/* Unit vector towards the light: normalize(-0.4, -0.45, 0.75). */
static const float LIGHT[3] = {-0.41590020f, -0.46788772f, 0.77981287f};

typedef struct {
    float t;
    float n[3];
    int m;
} hit;

static inline float dot3(const float a[3], const float b[3]) {
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

static inline void norm3(float v[3]) {
    float l = sqrtf(dot3(v, v));
    if (l > 0.0f) {
        v[0] /= l;
        v[1] /= l;
        v[2] /= l;
    }
}

static inline void set_hit(hit *h, float t, float nx, float ny, float nz, int m) {
    h->t = t;
    h->n[0] = nx;
    h->n[1] = ny;
    h->n[2] = nz;
    h->m = m;
}

/* Horizontal disk centred on (cx, cy) at height z, radius r. */
static void isect_disk(const float o[3], const float d[3], float cx, float cy, float z, float r,
                       int m, float tmin, hit *h) {
    if (fabsf(d[2]) < 1e-12f) return;
    float t = (z - o[2]) / d[2];
    if (!(t > tmin && t < h->t)) return;
    float x = o[0] + t * d[0] - cx, y = o[1] + t * d[1] - cy;
    if (x * x + y * y > r * r) return;
    set_hit(h, t, 0.0f, 0.0f, d[2] > 0.0f ? -1.0f : 1.0f, m);
}

/* Real roots of a t^2 + 2 b t + c = 0, ascending; returns how many (0, 1 or 2). Callers try
 * them in order, so they can apply their own range conditions. */
static int quad_roots(float a, float b, float c, float r[2]) {
    if (fabsf(a) < 1e-12f) {
        if (fabsf(b) < 1e-12f) return 0;
        r[0] = -c / (2.0f * b);
        return 1;
    }
    float disc = b * b - a * c;
    if (disc < 0.0f) return 0;
    float s = sqrtf(disc);
    /* numerically stable form */
    float q = -(b + copysignf(s, b));
    float t0 = q / a, t1 = (q != 0.0f) ? c / q : t0;
    r[0] = fminf(t0, t1);
    r[1] = fmaxf(t0, t1);
    return 2;
}

static void isect_sphere(const float o[3], const float d[3], float tmin, hit *h) {
    float p[3] = {o[0] - SPH_X, o[1] - SPH_Y, o[2] - SPH_Z};
    float r[2];
    int n = quad_roots(dot3(d, d), dot3(p, d), dot3(p, p) - SPH_R * SPH_R, r);
    for (int i = 0; i < n; i++) {
        float t = r[i];
        if (t > tmin && t < h->t) {
            set_hit(h, t, (p[0] + t * d[0]) / SPH_R, (p[1] + t * d[1]) / SPH_R,
                    (p[2] + t * d[2]) / SPH_R, M_SPHERE);
            return;
        }
    }
}

static void isect_box(const float o[3], const float d[3], float tmin, hit *h) {
    const float lo[3] = {BOX_X0, BOX_Y0, BOX_Z0}, hi[3] = {BOX_X1, BOX_Y1, BOX_Z1};
    float tn = -INFINITY, tf = INFINITY;
    int an = -1, af = -1;
    for (int a = 0; a < 3; a++) {
        if (fabsf(d[a]) < 1e-12f) {
            if (o[a] < lo[a] || o[a] > hi[a]) return;
            continue;
        }
        float t0 = (lo[a] - o[a]) / d[a], t1 = (hi[a] - o[a]) / d[a];
        if (t0 > t1) {
            float s = t0;
            t0 = t1;
            t1 = s;
        }
        if (t0 > tn) {
            tn = t0;
            an = a;
        }
        if (t1 < tf) {
            tf = t1;
            af = a;
        }
    }
    if (tn > tf) return;
    float t;
    int a;
    if (tn > tmin) {
        t = tn;
        a = an;
    } else {
        t = tf;
        a = af;
    }
    if (a < 0 || !(t > tmin && t < h->t)) return;
    float nn[3] = {0.0f, 0.0f, 0.0f};
    nn[a] = d[a] > 0.0f ? -1.0f : 1.0f;
    set_hit(h, t, nn[0], nn[1], nn[2], M_BOX);
}

static void isect_cylinder(const float o[3], const float d[3], float tmin, hit *h) {
    float px = o[0] - CYL_X, py = o[1] - CYL_Y;
    float r[2];
    int n = quad_roots(d[0] * d[0] + d[1] * d[1], px * d[0] + py * d[1],
                       px * px + py * py - CYL_R * CYL_R, r);
    for (int i = 0; i < n; i++) {
        float t = r[i];
        if (!(t > tmin && t < h->t)) continue;
        float z = o[2] + t * d[2];
        if (z < CYL_Z0 || z > CYL_Z1) continue;
        float nx = (px + t * d[0]) / CYL_R, ny = (py + t * d[1]) / CYL_R;
        if (nx * d[0] + ny * d[1] > 0.0f) {
            nx = -nx;
            ny = -ny;
        }
        set_hit(h, t, nx, ny, 0.0f, M_CYL_SIDE);
        break;
    }
    isect_disk(o, d, CYL_X, CYL_Y, CYL_Z1, CYL_R, M_CYL_CAP, tmin, h);
    isect_disk(o, d, CYL_X, CYL_Y, CYL_Z0, CYL_R, M_CYL_CAP, tmin, h);
}

static void isect_cone(const float o[3], const float d[3], float tmin, hit *h) {
    const float k = CONE_R / (CONE_ZA - CONE_Z0), k2 = k * k;
    float px = o[0] - CONE_X, py = o[1] - CONE_Y, pz = CONE_ZA - o[2];
    /* (px + t dx)^2 + (py + t dy)^2 = k^2 (pz - t dz)^2 */
    float r[2];
    int n = quad_roots(d[0] * d[0] + d[1] * d[1] - k2 * d[2] * d[2],
                       px * d[0] + py * d[1] + k2 * pz * d[2], px * px + py * py - k2 * pz * pz, r);
    for (int i = 0; i < n; i++) {
        float t = r[i];
        if (!(t > tmin && t < h->t)) continue;
        float z = o[2] + t * d[2];
        if (z < CONE_Z0 || z > CONE_ZA) continue;
        float nn[3] = {px + t * d[0], py + t * d[1], k2 * (CONE_ZA - z)};
        norm3(nn);
        if (dot3(nn, d) > 0.0f) {
            nn[0] = -nn[0];
            nn[1] = -nn[1];
            nn[2] = -nn[2];
        }
        set_hit(h, t, nn[0], nn[1], nn[2], M_CONE);
        break;
    }
    isect_disk(o, d, CONE_X, CONE_Y, CONE_Z0, CONE_R, M_CONE_BASE, tmin, h);
}

/* The removable object: a capped vertical cylinder. */
static void isect_object(const float o[3], const float d[3], float tmin, hit *h) {
    float px = o[0] - OBJ_X, py = o[1] - OBJ_Y;
    float r[2];
    int n = quad_roots(d[0] * d[0] + d[1] * d[1], px * d[0] + py * d[1],
                       px * px + py * py - OBJ_R * OBJ_R, r);
    for (int i = 0; i < n; i++) {
        float t = r[i];
        if (!(t > tmin && t < h->t)) continue;
        float z = o[2] + t * d[2];
        if (z < OBJ_Z0 || z > OBJ_Z1) continue;
        float nx = (px + t * d[0]) / OBJ_R, ny = (py + t * d[1]) / OBJ_R;
        if (nx * d[0] + ny * d[1] > 0.0f) nx = -nx, ny = -ny;
        set_hit(h, t, nx, ny, 0.0f, M_OBJ);
        break;
    }
    isect_disk(o, d, OBJ_X, OBJ_Y, OBJ_Z1, OBJ_R, M_OBJ, tmin, h);
}

static void isect_scene_obj(const float o[3], const float d[3], float tmin, float tmax, hit *h,
                            int with_obj) {
    h->t = tmax;
    h->m = M_NONE;
    if (with_obj) isect_object(o, d, tmin, h);
    isect_disk(o, d, 0.0f, 0.0f, GROUND_Z, GROUND_R, M_GROUND, tmin, h);
    isect_sphere(o, d, tmin, h);
    isect_box(o, d, tmin, h);
    isect_cylinder(o, d, tmin, h);
    isect_cone(o, d, tmin, h);
}

static void isect_scene(const float o[3], const float d[3], float tmin, float tmax, hit *h) {
    isect_scene_obj(o, d, tmin, tmax, h, 0);
}

/* ---------------------------------------------------------------- textures (linear RGB) */

static inline void rgb_set(float c[3], float r, float g, float b) {
    c[0] = r;
    c[1] = g;
    c[2] = b;
}

static inline int parity(float v) {
    return (int)floorf(v) & 1;
}

static void albedo(int m, const float p[3], float c[3]) {
    switch (m) {
    case M_GROUND: {
        float r = sqrtf(p[0] * p[0] + p[1] * p[1]);
        if (r > GROUND_RIM)
            rgb_set(c, 0.80f, 0.30f, 0.02f); /* orange rim */
        else if (parity((p[0] + 8.0f) / GROUND_CHECK) ^ parity((p[1] + 8.0f) / GROUND_CHECK))
            rgb_set(c, 0.70f, 0.70f, 0.65f);
        else
            rgb_set(c, 0.20f, 0.24f, 0.30f);
        break;
    }
    case M_SPHERE: {
        float x = p[0] - SPH_X, y = p[1] - SPH_Y, z = (p[2] - SPH_Z) / SPH_R;
        float lon = (atan2f(y, x) + PI_F) / TWO_PI * 12.0f;
        float lat = acosf(fmaxf(-1.0f, fminf(1.0f, z))) / PI_F * 6.0f;
        if (parity(lon) ^ parity(lat))
            rgb_set(c, 0.80f, 0.03f, 0.02f); /* red */
        else
            rgb_set(c, 0.85f, 0.65f, 0.02f); /* yellow */
        break;
    }
    case M_BOX:
        if (parity((p[0] + p[1] + p[2] + 8.0f) / (0.5f * BOX_STRIPE)))
            rgb_set(c, 0.02f, 0.08f, 0.75f); /* blue */
        else
            rgb_set(c, 0.80f, 0.80f, 0.80f); /* white */
        break;
    case M_CYL_SIDE:
        if (parity((p[2] - CYL_Z0) / (0.5f * CYL_BAND)))
            rgb_set(c, 0.03f, 0.55f, 0.06f); /* green */
        else
            rgb_set(c, 0.85f, 0.85f, 0.55f); /* cream */
        break;
    case M_CYL_CAP: {
        float x = p[0] - CYL_X, y = p[1] - CYL_Y;
        if (parity(sqrtf(x * x + y * y) / 0.07f))
            rgb_set(c, 0.03f, 0.55f, 0.06f);
        else
            rgb_set(c, 0.02f, 0.15f, 0.02f); /* dark green */
        break;
    }
    case M_CONE:
    case M_CONE_BASE: {
        float a = (atan2f(p[1] - CONE_Y, p[0] - CONE_X) + PI_F) / TWO_PI * 8.0f;
        if (parity(a))
            rgb_set(c, 0.70f, 0.03f, 0.65f); /* magenta */
        else
            rgb_set(c, 0.02f, 0.60f, 0.70f); /* cyan */
        break;
    }
    case M_OBJ: {
        float a = (atan2f(p[1] - OBJ_Y, p[0] - OBJ_X) + PI_F) / TWO_PI * 6.0f;
        if (parity((p[2] - OBJ_Z0) / (0.5f * OBJ_BAND) + a))
            rgb_set(c, 0.45f, 0.05f, 0.60f); /* purple */
        else
            rgb_set(c, 0.95f, 0.90f, 0.10f); /* lemon */
        break;
    }
    default:
        rgb_set(c, 0.0f, 0.0f, 0.0f);
    }
}

static inline float srgb_encode(float v) {
    v = fminf(fmaxf(v, 0.0f), 1.0f);
    return v <= 0.0031308f ? 12.92f * v : 1.055f * powf(v, 1.0f / 2.4f) - 0.055f;
}

/* The traced colour; *t_hit the distance of the first hit (INFINITY: none), *obj whether it is
 * the removable object. The object casts no shadow, so removing it changes nothing else. */
static float trace(const float o[3], const float d[3], float rgb[3], int with_obj, float *t_hit,
                   int *obj) {
    hit h;
    isect_scene_obj(o, d, 0.0f, INFINITY, &h, with_obj);
    *t_hit = h.m == M_NONE ? INFINITY : h.t;
    *obj = h.m == M_OBJ;
    if (h.m == M_NONE) {
        rgb[0] = rgb[1] = rgb[2] = 0.0f;
        return 0.0f;
    }
    float p[3] = {o[0] + h.t * d[0], o[1] + h.t * d[1], o[2] + h.t * d[2]};
    float c[3];
    albedo(h.m, p, c);
    float ndl = dot3(h.n, LIGHT);
    float lit = 0.0f, spec = 0.0f;
    if (ndl > 0.0f) {
        float so[3] = {p[0] + 1e-4f * h.n[0], p[1] + 1e-4f * h.n[1], p[2] + 1e-4f * h.n[2]};
        hit sh;
        isect_scene(so, LIGHT, 0.0f, INFINITY, &sh);
        if (sh.m == M_NONE) {
            lit = ndl;
            if (h.m == M_SPHERE) {
                /* reflect the light direction about n; compare with the direction to the eye */
                float rr[3] = {2.0f * ndl * h.n[0] - LIGHT[0], 2.0f * ndl * h.n[1] - LIGHT[1],
                               2.0f * ndl * h.n[2] - LIGHT[2]};
                float rv = -dot3(rr, d);
                if (rv > 0.0f) spec = SPEC * powf(rv, SPEC_EXP);
            }
        }
    }
    float s = AMBIENT + DIFFUSE * lit;
    for (int i = 0; i < 3; i++) rgb[i] = srgb_encode(c[i] * s + spec);
    return 1.0f;
}

float nrf_synth_trace(const float o[3], const float d[3], float rgb[3]) {
    float t;
    int obj;
    return trace(o, d, rgb, 0, &t, &obj);
}

/* ---------------------------------------------------------------- cameras */

static const double DEG = 3.14159265358979323846 / 180.0;

static uint64_t splitmix64(uint64_t x) {
    x += 0x9E3779B97F4A7C15ull;
    x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
    x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
    return x ^ (x >> 31);
}

/* Look-at c2w (row-major) for a camera at elevation el, azimuth az (radians), radius R. */
static void look_at(double el, double az, double c2w[16]) {
    double c[3] = {NRF_SYNTH_RADIUS * cos(el) * cos(az), NRF_SYNTH_RADIUS * cos(el) * sin(az),
                   NRF_SYNTH_RADIUS * sin(el)};
    double b[3] = {cos(el) * cos(az), cos(el) * sin(az), sin(el)}; /* camera +z (backwards) */
    /* right = normalize(up_world x back), up_world = +z */
    double r[3] = {-b[1], b[0], 0.0};
    double rl = sqrt(r[0] * r[0] + r[1] * r[1]);
    r[0] /= rl;
    r[1] /= rl;
    double u[3] = {b[1] * r[2] - b[2] * r[1], b[2] * r[0] - b[0] * r[2],
                   b[0] * r[1] - b[1] * r[0]}; /* up = back x right */
    for (int i = 0; i < 3; i++) {
        c2w[i * 4 + 0] = r[i];
        c2w[i * 4 + 1] = u[i];
        c2w[i * 4 + 2] = b[i];
        c2w[i * 4 + 3] = c[i];
    }
    c2w[12] = c2w[13] = c2w[14] = 0.0;
    c2w[15] = 1.0;
}

/* arc > 0 (degrees): the removal scene's cameras, all on one side, as a hand-held capture in
 * front of an object: train views spread over azimuths -90 +- arc/2 degrees (a low-discrepancy
 * sequence), elevations as the full-circle ones; val and test views on their rings within the
 * same arc. */
static nrf_status camera_arc(const char *split, int k, int n, uint64_t seed, double arc,
                             double c2w[16]);

nrf_status nrf_synth_camera(const char *split, int k, int n, uint64_t seed, double c2w[16]) {
    return camera_arc(split, k, n, seed, 0.0, c2w);
}

static nrf_status camera_arc(const char *split, int k, int n, uint64_t seed, double arc,
                             double c2w[16]) {
    if (!split || n < 1 || k < 0 || k >= n)
        return nrf_fail(NRF_ERR_ARG, "synth camera: bad view %d of %d", k, n);
    int which;
    if (strcmp(split, "train") == 0)
        which = 0;
    else if (strcmp(split, "val") == 0)
        which = 1;
    else if (strcmp(split, "test") == 0)
        which = 2;
    else
        return nrf_fail(NRF_ERR_ARG, "synth camera: unknown split '%s'", split);
    nrf_rng rng;
    /* per-split offset (independent of k) */
    nrf_rng_init(&rng, splitmix64(seed) ^ 0x5EEDCA3E5ull, 1000u + (uint64_t)which);
    double az0 = nrf_rng_f32(&rng) * 360.0 * DEG;
    double el, az;
    if (which == 0) {
        /* Fibonacci spiral, uniform in area over the band of elevations [15, 60] degrees,
         * jittered within each stratum. */
        nrf_rng jr;
        nrf_rng_init(&jr, splitmix64(seed ^ splitmix64((uint64_t)k + 1)), 2000u);
        double zlo = sin(15.0 * DEG), zhi = sin(60.0 * DEG);
        double u = 0.5 + 0.8 * (nrf_rng_f32(&jr) - 0.5);
        double z = zlo + (k + u) / n * (zhi - zlo);
        el = asin(z);
        az = az0 + k * 2.39996322972865332; /* golden angle */
        if (arc > 0) {
            double f = fmod(k * 0.61803398874989485 + 0.5 * u, 1.0);
            az = (-90.0 + arc * (f - 0.5)) * DEG;
        }
    } else {
        el = (which == 1 ? 45.0 : 30.0) * DEG;
        az = az0 + 2.0 * 3.14159265358979323846 * k / n;
        if (arc > 0) az = (-90.0 + arc * ((k + 0.5) / n - 0.5)) * DEG;
    }
    look_at(el, az, c2w);
    return NRF_OK;
}

/* ---------------------------------------------------------------- rendering and output */

/* px [h][w][4]; with the removable object when with_obj; mask [h][w] (or NULL): 0 where any
 * sample of the pixel sees the object first (counted with the object whatever with_obj says),
 * 255 elsewhere; depth [h][w] (or NULL): z-depth of the pixel centre's ray in DEPTH_UNIT steps,
 * 0 on a miss. */
static void render_view(const nrf_synth_opts *o, const double c2w[16], int view, uint8_t *px,
                        int with_obj, uint8_t *mask, uint16_t *depth) {
    const int W = o->width, H = o->height, S = o->samples_per_pixel;
    const float f = (float)(0.5 * W / tan(0.5 * NRF_SYNTH_CAMERA_ANGLE_X));
    float R[9], org[3];
    for (int i = 0; i < 3; i++) {
        for (int j = 0; j < 3; j++) R[i * 3 + j] = (float)c2w[i * 4 + j];
        org[i] = (float)c2w[i * 4 + 3];
    }
    const uint64_t vkey = splitmix64(o->seed ^ splitmix64(0xC0FFEEull + (uint64_t)view));
#pragma omp parallel for schedule(dynamic)
    for (int y = 0; y < H; y++) {
        for (int x = 0; x < W; x++) {
            nrf_rng rng;
            nrf_rng_init(&rng, splitmix64(vkey ^ (uint64_t)((int64_t)y * W + x)), 77u);
            float acc[3] = {0.0f, 0.0f, 0.0f};
            int hits = 0, on_obj = 0;
            for (int sy = 0; sy < S; sy++) {
                for (int sx = 0; sx < S; sx++) {
                    float jx = 0.5f, jy = 0.5f;
                    if (S > 1) {
                        jx = nrf_rng_f32(&rng);
                        jy = nrf_rng_f32(&rng);
                    }
                    float fx = (float)x + ((float)sx + jx) / (float)S;
                    float fy = (float)y + ((float)sy + jy) / (float)S;
                    /* camera space: x right, y up, looking down -z */
                    float dc[3] = {(fx - 0.5f * (float)W) / f, -(fy - 0.5f * (float)H) / f, -1.0f};
                    float d[3];
                    for (int i = 0; i < 3; i++)
                        d[i] = R[i * 3 + 0] * dc[0] + R[i * 3 + 1] * dc[1] + R[i * 3 + 2] * dc[2];
                    norm3(d);
                    float rgb[3], th;
                    int ob;
                    if (trace(org, d, rgb, with_obj, &th, &ob) > 0.0f) {
                        hits++;
                        for (int i = 0; i < 3; i++) acc[i] += rgb[i];
                    }
                    if (mask && !with_obj) { /* where the object would be */
                        float junk[3];
                        trace(org, d, junk, 1, &th, &ob);
                    }
                    on_obj |= ob;
                }
            }
            if (mask) mask[(size_t)y * W + x] = on_obj ? 0 : 255;
            if (depth) {
                float dc[3] = {((float)x + 0.5f - 0.5f * (float)W) / f,
                               -((float)y + 0.5f - 0.5f * (float)H) / f, -1.0f};
                float d[3], rgb[3], th;
                int ob;
                for (int i = 0; i < 3; i++)
                    d[i] = R[i * 3 + 0] * dc[0] + R[i * 3 + 1] * dc[1] + R[i * 3 + 2] * dc[2];
                float len = sqrtf(dot3(d, d));
                norm3(d);
                trace(org, d, rgb, with_obj, &th, &ob);
                double z = isfinite(th) ? th / len / DEPTH_UNIT : 0.0;
                depth[(size_t)y * W + x] = (uint16_t)(z > 65535 ? 65535 : lrint(z));
            }
            uint8_t *q = px + ((size_t)y * W + x) * 4;
            int a = (int)lrintf(255.0f * (float)hits / (float)(S * S));
            if (hits == 0 || a == 0) {
                q[0] = q[1] = q[2] = q[3] = 0;
                continue;
            }
            for (int i = 0; i < 3; i++) {
                float v = acc[i] / (float)hits; /* straight (un-premultiplied) colour */
                q[i] = (uint8_t)lrintf(255.0f * fminf(fmaxf(v, 0.0f), 1.0f));
            }
            q[3] = (uint8_t)a;
        }
    }
}

static cJSON *matrix_json(const double m[16]) {
    cJSON *rows = cJSON_CreateArray();
    if (!rows) return NULL;
    for (int i = 0; i < 4; i++) {
        cJSON *row = cJSON_CreateDoubleArray(m + 4 * i, 4);
        if (!row) {
            cJSON_Delete(rows);
            return NULL;
        }
        cJSON_AddItemToArray(rows, row);
    }
    return rows;
}

static nrf_status write_split(const char *dir, const char *split, int n, int view_base,
                              const nrf_synth_opts *o, nrf_image *img, uint8_t *mask,
                              uint16_t *depth) {
    /* the removal scene: the object in the training views of mode 1 only; masks where it is
     * (train, mode 1) or would be (val and test); depth everywhere */
    int train = !strcmp(split, "train");
    int with_obj = o->extra_object == 1 && train;
    int masks = o->extra_object && (!train || o->extra_object == 1);
    int depths = o->extra_object != 0;
    char sub[4096], path[4096], name[64];
    NRF_TRY(nrf_path_join(sub, sizeof sub, dir, split));
    NRF_TRY(nrf_mkdirs(sub));

    cJSON *root = cJSON_CreateObject();
    cJSON *frames = cJSON_CreateArray();
    if (!root || !frames) {
        cJSON_Delete(root);
        cJSON_Delete(frames);
        return nrf_fail(NRF_ERR_NOMEM, "synth: out of memory building JSON");
    }
    cJSON_AddNumberToObject(root, "camera_angle_x", NRF_SYNTH_CAMERA_ANGLE_X);
    if (depths) cJSON_AddNumberToObject(root, "depth_unit_scale_factor", DEPTH_UNIT);
    cJSON_AddItemToObject(root, "frames", frames);

    nrf_status st = NRF_OK;
    for (int k = 0; k < n && st == NRF_OK; k++) {
        double c2w[16];
        st = camera_arc(split, k, n, o->seed, o->extra_object ? o->arc_deg : 0.0, c2w);
        if (st != NRF_OK) break;
        render_view(o, c2w, view_base + k, img->data, with_obj, masks ? mask : NULL,
                    depths ? depth : NULL);
        snprintf(name, sizeof name, "r_%d.png", k);
        st = nrf_path_join(path, sizeof path, sub, name);
        if (st == NRF_OK) st = nrf_image_write_png(path, img);
        if (st == NRF_OK && masks) {
            nrf_image mi = {o->width, o->height, 1, mask};
            snprintf(name, sizeof name, "r_%d_mask.png", k);
            st = nrf_path_join(path, sizeof path, sub, name);
            if (st == NRF_OK) st = nrf_image_write_png(path, &mi);
        }
        if (st == NRF_OK && depths) {
            snprintf(name, sizeof name, "r_%d_depth.png", k);
            st = nrf_path_join(path, sizeof path, sub, name);
            if (st == NRF_OK) st = nrf_image_write_png16(path, depth, o->width, o->height, 1);
        }
        if (st != NRF_OK) break;

        cJSON *fr = cJSON_CreateObject();
        cJSON *mj = matrix_json(c2w);
        snprintf(name, sizeof name, "./%s/r_%d", split, k);
        if (!fr || !mj || !cJSON_AddStringToObject(fr, "file_path", name) ||
            !cJSON_AddNumberToObject(fr, "rotation", 0.0)) {
            cJSON_Delete(fr);
            cJSON_Delete(mj);
            st = nrf_fail(NRF_ERR_NOMEM, "synth: out of memory building JSON");
            break;
        }
        cJSON_AddItemToObject(fr, "transform_matrix", mj);
        cJSON_AddItemToArray(frames, fr);
        if (masks) {
            snprintf(name, sizeof name, "./%s/r_%d_mask.png", split, k);
            cJSON_AddStringToObject(fr, "mask_path", name);
        }
        if (depths) {
            snprintf(name, sizeof name, "./%s/r_%d_depth.png", split, k);
            cJSON_AddStringToObject(fr, "depth_file_path", name);
        }
    }
    if (st == NRF_OK) {
        char *text = cJSON_Print(root);
        if (!text) {
            st = nrf_fail(NRF_ERR_NOMEM, "synth: out of memory printing JSON");
        } else {
            snprintf(name, sizeof name, "transforms_%s.json", split);
            st = nrf_path_join(path, sizeof path, dir, name);
            if (st == NRF_OK) st = nrf_write_file_atomic(path, text, strlen(text));
            cJSON_free(text);
        }
    }
    cJSON_Delete(root);
    return st;
}

void nrf_synth_opts_default(nrf_synth_opts *o) {
    memset(o, 0, sizeof *o);
    o->width = 100;
    o->height = 100;
    o->n_train = 60;
    o->n_val = 10;
    o->n_test = 20;
    o->samples_per_pixel = 2;
    o->seed = 0;
}

nrf_status nrf_synth_write(const char *dir, const nrf_synth_opts *o) {
    if (!dir || !*dir) return nrf_fail(NRF_ERR_ARG, "synth: no output directory");
    if (!o) return nrf_fail(NRF_ERR_ARG, "synth: no options");
    if (o->width < 1 || o->height < 1 || o->width > NRF_IMAGE_MAX_SIDE ||
        o->height > NRF_IMAGE_MAX_SIDE ||
        (unsigned long long)o->width * (unsigned long long)o->height > NRF_IMAGE_MAX_PIXELS)
        return nrf_fail(NRF_ERR_ARG, "synth: bad image size %dx%d", o->width, o->height);
    if (o->n_train < 1 || o->n_val < 0 || o->n_test < 0 || o->n_train > NRF_SYNTH_MAX_VIEWS ||
        o->n_val > NRF_SYNTH_MAX_VIEWS || o->n_test > NRF_SYNTH_MAX_VIEWS)
        return nrf_fail(NRF_ERR_ARG, "synth: bad view counts %d/%d/%d (train >= 1, at most %d)",
                        o->n_train, o->n_val, o->n_test, NRF_SYNTH_MAX_VIEWS);
    if (o->samples_per_pixel < 1 || o->samples_per_pixel > NRF_SYNTH_MAX_SPP)
        return nrf_fail(NRF_ERR_ARG, "synth: samples_per_pixel %d not in [1, %d]",
                        o->samples_per_pixel, NRF_SYNTH_MAX_SPP);
    NRF_TRY(nrf_mkdirs(dir));

    if (o->extra_object < 0 || o->extra_object > 2)
        return nrf_fail(NRF_ERR_ARG, "synth: extra_object %d not 0, 1 or 2", o->extra_object);
    nrf_image img = {0};
    NRF_TRY(nrf_image_alloc(&img, o->width, o->height, 4));
    size_t np = (size_t)o->width * o->height;
    uint8_t *mask = malloc(np);
    uint16_t *depth = malloc(sizeof(uint16_t) * np);
    nrf_status st = mask && depth ? NRF_OK : nrf_fail(NRF_ERR_NOMEM, "synth: out of memory");
    if (st == NRF_OK) st = write_split(dir, "train", o->n_train, 0, o, &img, mask, depth);
    if (st == NRF_OK)
        st = write_split(dir, "val", o->n_val, NRF_SYNTH_MAX_VIEWS, o, &img, mask, depth);
    if (st == NRF_OK)
        st = write_split(dir, "test", o->n_test, 2 * NRF_SYNTH_MAX_VIEWS, o, &img, mask, depth);
    free(mask);
    free(depth);
    nrf_image_free(&img);
    if (st != NRF_OK) return nrf_fail_prefix(st, "synth: %s", dir);
    return NRF_OK;
}
