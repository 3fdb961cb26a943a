#include "view/view.h"

#include "core/fs.h"
#include "core/log.h"
#include "core/mem.h"
#include "io/nrf.h"
#include "model/arch_baked.h"
#include "model/view.h"
#include "scene/frame.h"

#include <arpa/inet.h>
#include <civetweb.h>
#include <cjson/cJSON.h>
#include <errno.h>
#include <fcntl.h>
#include <malloc.h>
#include <math.h>
#include <omp.h>
#include <pthread.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

#define HIST_CAP 2048
#define JPEG_MOVING 40 /* nerfstudio's qualities: 40 while moving, 75 when still */
#define JPEG_STILL 75

typedef struct {
    float c2w[12]; /* camera-to-world in the dataset's (input) frame, row-major 3x4 */
    float fov;     /* vertical field of view, degrees */
    int w, h;      /* the page's picture size */
    int mode;      /* 0 rgb, 1 depth, 2 opacity */
    float bg[3];
    int moving;
} cam_req;

typedef struct {
    struct mg_connection *conn;
    int used, busy;
    uint64_t gen;
    cam_req cam; /* the latest camera */
    uint64_t seq, done_seq;
    int has_cam, done_full;
    uint64_t done_version; /* snapshot the last full frame came from */
    double done_time;
    cam_req still;
    int still_pending, still_png;
    long still_id;
    int max_res; /* long side of this page's refined frames */
    int pausing; /* this page asked for the pause that holds training */
    int gl;      /* the page draws a moving camera's RGB frames from the baked copy itself */
} session;

/* The baked copy's states. */
enum { BK_NONE, BK_BAKING, BK_READY, BK_FAILED };

typedef struct bake_job bake_job;

struct nrf_viewer {
    struct mg_context *ctx;
    nrf_viewer_opts o;
    int training, ncores;
    nrf_model *model; /* view: rendered directly; train: the training model (hook only) */
    nrf_model snap[2];
    int n_snap, front, reading, writing;
    uint64_t version, version_seen;
    double last_copy, copy_cost;
    pthread_mutex_t mu;
    pthread_cond_t cv;
    pthread_t worker;
    int worker_on, quit, lib_on;
    session s[NRF_VIEWER_MAX_CLIENTS];
    int n_clients, rr;
    uint64_t gen;
    char token[33];      /* this process's secret: in the page it serves, asked of every socket */
    int need_token;      /* not loopback: every request needs the token (the page's too) */
    int any_host;        /* a wildcard --host: any Host name reaches it (the token guards it all) */
    char host[260];      /* the --host given, as a Host header names it ([v6] in brackets) */
    unsigned char *page; /* index.html with the token in it */
    size_t page_n;
    float frame[12], near, far;
    char *hello; /* the static part of the hello message (a JSON object body) */
    /* training */
    volatile int *stop;
    int paused, done, has_prog;
    int stats_due; /* pause or share changed: every page hears it now */
    int resumed;   /* a pause ended: the next step is sent at once (training went on) */
    double share;
    nrf_train_progress prog;
    float hist[HIST_CAP][4]; /* step, loss, psnr, elapsed */
    int hn;
    double hist_every, hist_last;
    /* rendering */
    double rps; /* measured rays per second of this renderer */
    /* Sharing the cores with training, by time: between two steps, when the renderer has work
     * and the time it held the gate stays within its share, the training thread opens the gate
     * and waits while the renderer renders on every core, until its time is used or it has no
     * more work; then training goes on, on every core. The renderer renders only inside an open
     * gate, so the two never run at once (a training step on one core while the other renders
     * ran at 0.58 of a step on two, and lost more steps than the share). */
    int gate_open, in_band, want;         /* open between steps; rendering inside it; has a job */
    int train_full;                       /* threads of training alone */
    double gate_t0, gate_time, gate_last; /* accounting since the first frame */
    long steps_shared, steps_all, frames_sent;
    double band_time; /* seconds the renderer spent in bands while training */
    /* The baked copy: frames of a moving camera come from it (drawn by the page, or by the
     * worker). Set once (BK_READY) and never changed while the viewer runs, so the HTTP threads
     * may serve bk_bytes and the worker render bk without a lock once they saw the state. */
    int bk_state;
    nrf_model *bk;           /* BK_READY: bk_own, or the viewed model when it is a baked one */
    nrf_model *bk_own;       /* loaded or baked here (freed with the viewer) */
    unsigned char *bk_bytes; /* its .nrf file: GET /baked.nrf */
    size_t bk_n;
    double bk_secs; /* how long the bake took (0: loaded) */
    char bk_why[400];
    int bk_due;    /* the state changed: every page hears it */
    bake_job *job; /* the bake in progress (BK_BAKING) */
};

void nrf_viewer_opts_default(nrf_viewer_opts *o) {
    o->host = "127.0.0.1";
    o->port = 7007;
    o->max_res = 512;
    o->target_fps = 15;
    o->share = 0.25;
    o->threads = 0;
}

/* ---- helpers ---- */

static void add_floats(char **p, size_t *left, const float *v, int n) {
    for (int i = 0; i < n; i++) {
        int k = snprintf(*p, *left, "%s%.7g", i ? "," : "[", (double)v[i]);
        if (k < 0 || (size_t)k >= *left) return;
        *p += k, *left -= (size_t)k;
    }
    int k = snprintf(*p, *left, "]");
    if (k > 0 && (size_t)k < *left) *p += k, *left -= (size_t)k;
}

/* --host names this machine's loopback (127.0.0.0/8, ::1 or localhost): only this machine reaches
 * the server, so the page is served without the token in the address (the page carries it). */
static int binds_loopback(const char *host) {
    char name[256];
    size_t n = strlen(host);
    if (n >= sizeof name) return 0;
    memcpy(name, host, n + 1);
    if (n > 2 && name[0] == '[' && name[n - 1] == ']')
        memmove(name, name + 1, n - 2), name[n - 2] = 0;
    struct in_addr a4;
    struct in6_addr a6;
    if (inet_pton(AF_INET, name, &a4) == 1) return (ntohl(a4.s_addr) >> 24) == 127;
    if (inet_pton(AF_INET6, name, &a6) == 1) return IN6_IS_ADDR_LOOPBACK(&a6);
    return !strcasecmp(name, "localhost");
}

static int random_token(char out[33]) {
    unsigned char b[16];
    int fd = open("/dev/urandom", O_RDONLY | O_CLOEXEC);
    if (fd < 0) return 0;
    ssize_t n = read(fd, b, sizeof b);
    close(fd);
    if (n != (ssize_t)sizeof b) return 0;
    for (int i = 0; i < 16; i++) snprintf(out + 2 * i, 3, "%02x", b[i]);
    return 1;
}

static int same_token(const char *a, const char *b) {
    size_t n = strlen(b);
    if (strlen(a) != n) return 0;
    unsigned d = 0;
    for (size_t i = 0; i < n; i++) d |= (unsigned)(a[i] ^ b[i]);
    return d == 0;
}

/* The page's camera as a pinhole camera of w x h in the model's frame, with the intrinsics
 * `nerfc render --camera-path` gives a camera_path.json entry (fy = fx = 0.5 h / tan(fov / 2),
 * principal point at the centre). */
static void make_camera(const nrf_viewer *v, const cam_req *r, int w, int h, nrf_camera *cam) {
    memset(cam, 0, sizeof *cam);
    double f = 0.5 * h / tan(0.5 * (double)r->fov * M_PI / 180.0);
    cam->fx = cam->fy = (float)f;
    cam->cx = 0.5f * w;
    cam->cy = 0.5f * h;
    cam->w = w;
    cam->h = h;
    memcpy(cam->c2w, r->c2w, sizeof cam->c2w);
    nrf_frame_pose(v->frame, cam->c2w);
}

/* ---- sending (worker thread; v->mu held on entry and exit) ---- */

/* Writes one message to session k if it is still the connection of generation gen. The session
 * is marked busy meanwhile, so its close handler waits for the write to end. */
static int send_locked(nrf_viewer *v, int k, uint64_t gen, int opcode, const void *data,
                       size_t len) {
    session *s = &v->s[k];
    if (!s->used || s->gen != gen) return 0;
    s->busy = 1;
    struct mg_connection *c = s->conn;
    pthread_mutex_unlock(&v->mu);
    int rc = mg_websocket_write(c, opcode, data, len);
    pthread_mutex_lock(&v->mu);
    s->busy = 0;
    pthread_cond_broadcast(&v->cv);
    return rc > 0;
}

static int stats_json(const nrf_viewer *v, char *buf, size_t cap) {
    const nrf_train_progress *p = &v->prog;
    return snprintf(buf, cap,
                    "{\"type\":\"stats\",\"training\":%d,\"done\":%d,\"paused\":%d,\"share\":%.3g,"
                    "\"step\":%lld,\"loss\":%.6g,\"psnr\":%.4f,\"lr\":%.4g,\"rays_per_sec\":%.1f,"
                    "\"elapsed\":%.3f,\"eta\":%.1f,\"render_rays_per_sec\":%.0f}",
                    v->training, v->done, v->paused, v->share, (long long)p->step,
                    v->has_prog ? p->loss : 0, v->has_prog ? p->psnr : 0, p->lr, p->rays_per_sec,
                    p->elapsed, p->eta, v->rps);
}

/* The baked copy's state as JSON members (mu held): "state" none, baking, ready or failed; when
 * ready the asset's size, lattice and blocks and how long the bake took, when failed why. */
static int baked_json(const nrf_viewer *v, char *buf, size_t cap) {
    static const char *names[] = {"none", "baking", "ready", "failed"};
    int n = snprintf(buf, cap, "\"state\":\"%s\"", names[v->bk_state]);
    if (n < 0 || (size_t)n >= cap) return -1;
    if (v->bk_state == BK_READY) {
        const nrf_baked *b = nrf_baked_of(v->bk);
        int k = snprintf(buf + n, cap - (size_t)n,
                         ",\"url\":\"/baked.nrf\",\"bytes\":%zu,\"res\":%d,\"blocks\":%d,"
                         "\"seconds\":%.2f",
                         v->bk_n, b ? b->res : 0, b ? b->nb : 0, v->bk_secs);
        return k < 0 || (size_t)k >= cap - (size_t)n ? -1 : n + k;
    }
    if (v->bk_state == BK_FAILED) { /* the reason, escaped as a JSON string */
        size_t o = (size_t)n;
        const char *key = ",\"reason\":\"";
        if (o + strlen(key) + 2 >= cap) return -1;
        memcpy(buf + o, key, strlen(key));
        o += strlen(key);
        for (const unsigned char *c = (const unsigned char *)v->bk_why; *c && o + 8 < cap; c++) {
            if (*c == '"' || *c == '\\')
                buf[o++] = '\\', buf[o++] = (char)*c;
            else if (*c < 0x20)
                o += (size_t)snprintf(buf + o, cap - o, "\\u%04x", *c);
            else
                buf[o++] = (char)*c;
        }
        buf[o++] = '"';
        buf[o] = 0;
        return (int)o;
    }
    return n;
}

/* ---- rendering (worker thread) ---- */

typedef struct {
    float *o, *d, *rgb, *depth, *opacity;
    unsigned char *rgb8;
    size_t cap;
} frame_buf;

static int frame_buf_reserve(frame_buf *b, size_t n) {
    if (n <= b->cap) return 1;
    nrf_free(b->o), nrf_free(b->d), nrf_free(b->rgb), nrf_free(b->depth), nrf_free(b->opacity);
    free(b->rgb8);
    b->o = nrf_alloc(sizeof(float) * 3 * n);
    b->d = nrf_alloc(sizeof(float) * 3 * n);
    b->rgb = nrf_alloc(sizeof(float) * 3 * n);
    b->depth = nrf_alloc(sizeof(float) * n);
    b->opacity = nrf_alloc(sizeof(float) * n);
    b->rgb8 = malloc(3 * n);
    b->cap = n;
    if (b->o && b->d && b->rgb && b->depth && b->opacity && b->rgb8) return 1;
    b->cap = 0;
    return 0;
}

static void frame_buf_free(frame_buf *b) {
    nrf_free(b->o), nrf_free(b->d), nrf_free(b->rgb), nrf_free(b->depth), nrf_free(b->opacity);
    free(b->rgb8);
    memset(b, 0, sizeof *b);
}

/* The model frames come from: the loaded one, or the newest snapshot (marked as being read).
 * NULL while training has not produced one. mu held. */
static nrf_model *acquire_model(nrf_viewer *v, int64_t *step) {
    if (!v->training) {
        *step = v->model->step;
        return v->model;
    }
    if (v->front < 0) return NULL;
    v->reading = v->front;
    v->version_seen = v->version;
    *step = v->snap[v->front].step;
    return &v->snap[v->front];
}

static void release_model(nrf_viewer *v) {
    v->reading = -1;
}

/* Waits on the viewer's condition for at most ms milliseconds (mu held). */
static void wait_ms(nrf_viewer *v, int ms) {
    struct timespec ts;
    clock_gettime(CLOCK_REALTIME, &ts);
    ts.tv_nsec += ms * 1000000L;
    if (ts.tv_nsec >= 1000000000L) ts.tv_sec++, ts.tv_nsec -= 1000000000L;
    pthread_cond_timedwait(&v->cv, &v->mu, &ts);
}

/* While training: waits for the gate and enters it (1), or gives up when the viewer quits (0).
 * Without training (or once it is done) the cores are the renderer's. mu not held. */
static int gate_enter(nrf_viewer *v) {
    if (!v->training) return 1;
    pthread_mutex_lock(&v->mu);
    while (!v->gate_open && !v->done && !v->quit) wait_ms(v, 50);
    int ok = !v->quit;
    if (ok) v->in_band = 1;
    pthread_mutex_unlock(&v->mu);
    return ok;
}

static void gate_exit(nrf_viewer *v, double secs) {
    if (!v->training) return;
    pthread_mutex_lock(&v->mu);
    v->in_band = 0;
    if (!v->done) v->band_time += secs;
    pthread_cond_broadcast(&v->cv);
    pthread_mutex_unlock(&v->mu);
}

/* Renders cam into b in bands of rows; between bands (when interruptible) gives up if session
 * k got a newer camera. Returns 1 done, 0 interrupted, -1 failed. mu not held. */
static int render_bands(nrf_viewer *v, nrf_model *m, const nrf_camera *cam, const float bg[3],
                        frame_buf *b, int k, uint64_t seq, int interruptible, double *secs) {
    int w = cam->w, h = cam->h;
    /* bands of about 5 ms while training (training waits for the band in progress before it
     * takes the cores back), else 50 ms */
    int sharing = v->training && !v->done;
    double band_rays = v->rps * (sharing ? 0.005 : 0.05);
    /* no throughput measured yet (a baked copy draws the moving camera): an eighth of the frame */
    if (v->rps <= 0 && !sharing) band_rays = (double)w * h / 8;
    if (band_rays < (sharing ? 256 : 4096)) band_rays = sharing ? 256 : 4096;
    int rows = interruptible ? (int)(band_rays / w) : h;
    if (rows < 1) rows = 1;
    for (int y0 = 0; y0 < h; y0 += rows) {
        int y1 = y0 + rows < h ? y0 + rows : h;
        if (!gate_enter(v)) return 0;
        double t0 = nrf_now();
#pragma omp parallel for schedule(static)
        for (int y = y0; y < y1; y++)
            for (int x = 0; x < w; x++) {
                size_t i = (size_t)y * w + x;
                nrf_camera_ray(cam, (float)x + 0.5f, (float)y + 0.5f, b->o + 3 * i, b->d + 3 * i);
            }
        size_t i0 = (size_t)y0 * w;
        int n = (y1 - y0) * w;
        nrf_status st = nrf_model_render(m, n, b->o + 3 * i0, b->d + 3 * i0, bg, b->rgb + 3 * i0,
                                         b->depth + i0, b->opacity + i0);
        double tb = nrf_now() - t0;
        *secs += tb;
        gate_exit(v, tb);
        if (st != NRF_OK) return -1;
        if (interruptible && y1 < h) {
            pthread_mutex_lock(&v->mu);
            int stale = v->quit || !v->s[k].used || v->s[k].seq != seq;
            pthread_mutex_unlock(&v->mu);
            if (stale) return 0;
        }
    }
    return 1;
}

typedef struct {
    int k;
    uint64_t gen, seq;
    int kind; /* 0 moving/low frame, 1 full frame (interruptible), 2 still */
    cam_req r;
    int png, max_res;
    long id;
} job;

/* The next job, round robin over the sessions (mu held). Returns 0 when there is none. */
static int pick_job(nrf_viewer *v, double now, job *j) {
    for (int t = 0; t < NRF_VIEWER_MAX_CLIENTS; t++) {
        int k = (v->rr + t) % NRF_VIEWER_MAX_CLIENTS;
        session *s = &v->s[k];
        if (!s->used) continue;
        j->k = k;
        j->gen = s->gen;
        j->seq = s->seq;
        j->png = 0;
        j->id = 0;
        j->max_res = s->max_res;
        if (s->still_pending) {
            j->kind = 2;
            j->r = s->still;
            j->png = s->still_png;
            j->id = s->still_id;
            s->still_pending = 0;
        } else if (!s->has_cam) {
            continue;
        } else if (s->seq != s->done_seq) {
            j->kind = 0;
            j->r = s->cam;
            if (s->gl && s->cam.mode == 0 && v->bk_state == BK_READY) {
                /* the page draws this camera from the baked copy: only a still one needs a
                 * frame, the model's own at full size */
                if (s->cam.moving) {
                    s->done_seq = s->seq, s->done_full = 0;
                    continue;
                }
                j->kind = 1;
            }
        } else if (!s->done_full && !s->cam.moving) {
            j->kind = 1;
            j->r = s->cam;
        } else if (v->training && !s->cam.moving && v->version != s->done_version &&
                   now - s->done_time > 1.0) {
            j->kind = 1; /* training went on: the picture is refreshed */
            j->r = s->cam;
        } else {
            continue;
        }
        v->rr = (k + 1) % NRF_VIEWER_MAX_CLIENTS;
        return 1;
    }
    return 0;
}

static int clampi(int x, int lo, int hi) {
    return x < lo ? lo : x > hi ? hi : x;
}

/* Runs one job (mu held on entry and exit; released while rendering). The frame of a moving
 * camera comes from the baked copy where there is one, at full size. */
static void run_job(nrf_viewer *v, const job *j, frame_buf *b) {
    int64_t step = 0;
    int baked = j->kind == 0 && v->bk_state == BK_READY;
    nrf_model *m = baked ? v->bk : acquire_model(v, &step);
    if (!m) return; /* no snapshot yet: the session keeps its request */
    if (baked) step = m->step;
    const char *source = nrf_baked_of(m) ? "baked" : "neural";
    int threads = v->o.threads > 0 ? v->o.threads : v->ncores;
    int shared = v->training && !v->done;
    if (shared) {
        threads = v->ncores;
        v->want = 1;
    }
    double rps = v->rps;
    int max_res = j->max_res;
    float near = v->near, far = v->far;
    pthread_mutex_unlock(&v->mu);

    omp_set_num_threads(threads);
    const cam_req *r = &j->r;
    int w = r->w, h = r->h;
    if (j->kind != 2) { /* full size: max_res on the long side */
        int longest = w > h ? w : h;
        if (longest > max_res) {
            double s = (double)max_res / longest;
            w = clampi((int)lround(w * s), 1, NRF_VIEWER_MAX_SIDE);
            h = clampi((int)lround(h * s), 1, NRF_VIEWER_MAX_SIDE);
        }
    }
    int full = j->kind != 0;
    if (j->kind == 0 && !baked) { /* the resolution the measured throughput allows at the target
                                     rate */
        double budget = rps / v->o.target_fps, sc = sqrt(budget / ((double)w * h));
        if (sc < 1.0 / 16) sc = 1.0 / 16;
        if (sc >= 1) {
            full = 1;
        } else {
            int lh = (int)lround(h * sc);
            if (lh < 30) lh = 30 < h ? 30 : h;
            int lw = clampi((int)lround((double)w * lh / h), 1, w);
            w = lw, h = lh;
        }
    }
    nrf_camera cam;
    make_camera(v, r, w, h, &cam);
    double secs = 0;
    int done = -1;
    if (frame_buf_reserve(b, (size_t)w * h))
        done = render_bands(v, m, &cam, r->bg, b, j->k, j->seq, j->kind == 1, &secs);
    unsigned char *img = NULL;
    size_t img_n = 0;
    if (done == 1 && gate_enter(v)) {
        double te = nrf_now();
        nrf_view_to_rgb8(r->mode, w * h, b->rgb, b->depth, b->opacity, near, far, b->rgb8);
        int q = full || baked ? JPEG_STILL : JPEG_MOVING; /* a baked frame is full size */
        nrf_status es = j->png ? nrf_view_encode_png(b->rgb8, w, h, &img, &img_n)
                               : nrf_view_encode_jpeg(b->rgb8, w, h, q, &img, &img_n);
        if (es != NRF_OK) done = -1;
        gate_exit(v, nrf_now() - te);
    } else if (done == 1) {
        done = 0; /* stopped while waiting */
    }
    char head[512];
    int hn = 0;
    if (done == 1)
        hn = snprintf(head, sizeof head,
                      "{\"type\":\"%s\",\"id\":%ld,\"seq\":%llu,\"w\":%d,\"h\":%d,\"full\":%d,"
                      "\"format\":\"%s\",\"ms\":%.1f,\"step\":%lld,\"mode\":%d,"
                      "\"source\":\"%s\"}",
                      j->kind == 2 ? "still" : "frame", j->id, (unsigned long long)j->seq, w, h,
                      full, j->png ? "png" : "jpeg", secs * 1000, (long long)step, r->mode, source);
    unsigned char *msg = NULL;
    size_t msg_n = 0;
    if (done == 1 && hn > 0 && (size_t)hn < sizeof head) {
        msg_n = 4 + (size_t)hn + img_n;
        msg = malloc(msg_n);
        if (msg) {
            msg[0] = (unsigned char)(hn & 255), msg[1] = (unsigned char)((hn >> 8) & 255);
            msg[2] = msg[3] = 0;
            memcpy(msg + 4, head, (size_t)hn);
            memcpy(msg + 4 + hn, img, img_n);
        }
    }
    free(img);

    pthread_mutex_lock(&v->mu);
    if (!baked) release_model(v);
    if (secs > 0 && done >= 0 && !baked) { /* the throughput of the model's own frames */
        double rays = (double)w * h;
        if (done == 0) rays *= 0.5; /* about half way, on average */
        double x = rays / secs;
        v->rps = v->rps <= 0 ? x : 0.5 * v->rps + 0.5 * x;
    }
    v->want = 0;
    session *s = &v->s[j->k];
    if (done == 1 && s->used && s->gen == j->gen && j->kind != 2) {
        s->done_seq = j->seq;
        s->done_full = full;
        if (full) s->done_version = v->version, s->done_time = nrf_now();
    }
    if (done == -1) nrf_log("viewer: frame of %dx%d failed: %s", w, h, nrf_last_error());
    if (msg) send_locked(v, j->k, j->gen, MG_WEBSOCKET_OPCODE_BINARY, msg, msg_n);
    if (msg && j->kind != 2) v->frames_sent++;
    free(msg);
}

static void *worker_main(void *arg) {
    nrf_viewer *v = arg;
    frame_buf b = {0};
    double last_stats = 0;
    pthread_mutex_lock(&v->mu);
    while (!v->quit) {
        double now = nrf_now();
        if (v->training && v->n_clients > 0 && (now - last_stats > 0.5 || v->stats_due)) {
            v->stats_due = 0;
            char buf[1024];
            int n = stats_json(v, buf, sizeof buf);
            for (int k = 0; k < NRF_VIEWER_MAX_CLIENTS && n > 0; k++)
                if (v->s[k].used)
                    send_locked(v, k, v->s[k].gen, MG_WEBSOCKET_OPCODE_TEXT, buf, (size_t)n);
            last_stats = now;
            continue;
        }
        if (v->bk_due) { /* the baked copy is ready (or will not be): every page hears it */
            v->bk_due = 0;
            char buf[600];
            int n = snprintf(buf, sizeof buf, "{\"type\":\"baked\",");
            int k = baked_json(v, buf + n, sizeof buf - (size_t)n - 1);
            if (k > 0) {
                buf[n + k] = '}', buf[n + k + 1] = 0;
                for (int i = 0; i < NRF_VIEWER_MAX_CLIENTS; i++)
                    if (v->s[i].used)
                        send_locked(v, i, v->s[i].gen, MG_WEBSOCKET_OPCODE_TEXT, buf, strlen(buf));
            }
            continue;
        }
        job j;
        if (!(v->training && v->front < 0) && pick_job(v, now, &j)) {
            run_job(v, &j, &b);
            continue;
        }
        wait_ms(v, 20);
    }
    pthread_mutex_unlock(&v->mu);
    frame_buf_free(&b);
    return NULL;
}

/* ---- the training hook (training thread) ---- */

double nrf_viewer_train_hook(void *user, const nrf_model *m, const nrf_train_progress *p) {
    nrf_viewer *v = user;
    double t0 = nrf_now();
    pthread_mutex_lock(&v->mu);
    v->prog = *p;
    v->has_prog = 1;
    if (v->resumed) v->stats_due = 1, v->resumed = 0;
    if (t0 - v->hist_last >= v->hist_every) {
        if (v->hn == HIST_CAP) { /* keep every other point, and push half as often */
            for (int i = 0; i < HIST_CAP / 2; i++) memcpy(v->hist[i], v->hist[2 * i], 16);
            v->hn = HIST_CAP / 2;
            v->hist_every *= 2;
        }
        float *e = v->hist[v->hn++];
        e[0] = (float)p->step, e[1] = (float)p->loss, e[2] = (float)p->psnr;
        e[3] = (float)p->elapsed;
        v->hist_last = t0;
    }
    /* a new snapshot when someone watches, the renderer has used the last one, and copies
     * stay under a few per cent of the time */
    int b = -1;
    if (v->n_clients > 0 && (v->front < 0 || v->version_seen == v->version) &&
        t0 - v->last_copy > 0.2 && t0 - v->last_copy > 20 * v->copy_cost) {
        b = v->front < 0 ? 0 : 1 - v->front;
        if (b == v->reading) b = -1; /* a frame still reads it: next step */
        if (b >= 0) v->writing = b;
    }
    pthread_mutex_unlock(&v->mu);
    if (b >= 0) {
        nrf_model *d = &v->snap[b];
        memcpy(d->params, m->params, sizeof(float) * m->n_params);
        if (m->ops->copy_state) m->ops->copy_state(d, m);
        d->step = m->step;
        double t1 = nrf_now();
        pthread_mutex_lock(&v->mu);
        v->front = b;
        v->writing = -1;
        v->version++;
        v->last_copy = t1;
        v->copy_cost = v->copy_cost > 0 ? 0.8 * v->copy_cost + 0.2 * (t1 - t0) : t1 - t0;
        pthread_cond_broadcast(&v->cv);
        pthread_mutex_unlock(&v->mu);
    }
    /* pause: training waits here until the page resumes it (or the run is stopped) */
    double paused = 0;
    pthread_mutex_lock(&v->mu);
    if (v->paused) {
        double tp = nrf_now();
        v->gate_open = 1; /* training is idle: frames may render meanwhile */
        pthread_cond_broadcast(&v->cv);
        while (v->paused && !v->quit && !(v->stop && *v->stop)) wait_ms(v, 50);
        paused = nrf_now() - tp;
        v->resumed = 1;
        v->gate_t0 += paused; /* the pause is not the renderer's time */
        v->gate_open = 0;
        while (v->in_band && !v->quit) wait_ms(v, 2);
    }
    /* the renderer's turn: when it has a job and its time stays within its share (at most a
     * second of credit is kept), it has every core until the time is used or the job is done */
    double now = nrf_now();
    if (v->gate_t0 <= 0) v->gate_t0 = now;
    double allowed = v->share * (now - v->gate_t0);
    if (v->gate_time < allowed - 1.0) v->gate_time = allowed - 1.0;
    int open = v->want && v->gate_time < allowed;
    v->steps_all++;
    v->steps_shared += open;
    if (open) {
        v->gate_open = 1;
        pthread_cond_broadcast(&v->cv);
        for (;;) {
            double t = nrf_now();
            if (v->quit || !v->want || (v->stop && *v->stop) ||
                v->gate_time + (t - now) >= v->share * (t - v->gate_t0))
                break;
            wait_ms(v, 1);
        }
        v->gate_open = 0;
        /* the band in progress ends first (bands are short while training) */
        while (v->in_band && !v->quit) wait_ms(v, 1);
        double t1 = nrf_now();
        v->gate_time += t1 - now;
    }
    v->gate_last = nrf_now();
    pthread_mutex_unlock(&v->mu);
    omp_set_num_threads(v->train_full);
    return paused;
}

void nrf_viewer_training_done(nrf_viewer *v) {
    if (!v) return;
    pthread_mutex_lock(&v->mu);
    v->done = 1;
    v->paused = 0;
    for (int k = 0; k < NRF_VIEWER_MAX_CLIENTS; k++) v->s[k].pausing = 0;
    v->gate_open = 0;
    pthread_cond_broadcast(&v->cv);
    double span = v->gate_last - v->gate_t0;
    if (v->frames_sent > 0 && span > 0)
        nrf_log("viewer: %ld frames while training; the renderer had %.0f%% of the steps and "
                "worked %.0f%% of the time on all %d cores",
                v->frames_sent, 100.0 * v->steps_shared / (v->steps_all ? v->steps_all : 1),
                100.0 * v->band_time / span, v->ncores);
    pthread_mutex_unlock(&v->mu);
    omp_set_num_threads(v->train_full); /* what follows training has every core again */
}

/* ---- HTTP ---- */

static nrf_viewer *viewer_of(const struct mg_connection *c) {
    return mg_get_user_data(mg_get_context(c));
}

/* The Host header names this server exactly: localhost, 127.0.0.1, [::1] or the --host given,
 * with the port it listens on (no port: HTTP's 80). A page of another site that resolves its own
 * name to 127.0.0.1 sends its own name (DNS rebinding), and so does one that only begins like an
 * address (127.0.0.1.attacker.example). Behind a wildcard --host any name may reach the machine:
 * there the token guards every request. */
static int host_ok(const nrf_viewer *v, const char *h, int port) {
    if (v->any_host) return 1;
    if (!h) return 0;
    char name[264];
    size_t n = strlen(h);
    if (n == 0 || n >= sizeof name) return 0;
    memcpy(name, h, n + 1);
    char *c = name[0] == '[' ? strchr(name, ']') : name;
    if (!c) return 0;
    c = strchr(c, ':');
    long got = 80;
    if (c) {
        char *end;
        *c = 0;
        if (c[1] < '0' || c[1] > '9') return 0;
        got = strtol(c + 1, &end, 10);
        if (*end) return 0;
    }
    if (got != port) return 0;
    return !strcasecmp(name, "localhost") || !strcmp(name, "127.0.0.1") || !strcmp(name, "[::1]") ||
           !strcasecmp(name, v->host);
}

/* A browser names the page that opens a WebSocket in Origin, and no page can forge it: only a
 * page served from the Host just checked (this server's own) may connect. A client that sends no
 * Origin is no browser, and still needs the token. */
static int origin_ok(struct mg_connection *c) {
    const char *o = mg_get_header(c, "Origin"), *h = mg_get_header(c, "Host");
    if (!o) return 1;
    return h && !strncmp(o, "http://", 7) && !strcasecmp(o + 7, h);
}

static int token_ok(struct mg_connection *c, const nrf_viewer *v) {
    const struct mg_request_info *ri = mg_get_request_info(c);
    char got[64];
    if (ri->query_string &&
        mg_get_var(ri->query_string, strlen(ri->query_string), "token", got, sizeof got) > 0 &&
        same_token(got, v->token))
        return 1;
    const char *cookie = mg_get_header(c, "Cookie");
    if (cookie && mg_get_cookie(cookie, "nerfc_token", got, sizeof got) > 0 &&
        same_token(got, v->token))
        return 1;
    return 0;
}

/* An error response written by hand (civetweb's own one is not sent on WebSocket upgrades). */
static void send_error(struct mg_connection *c, int code, const char *text) {
    const char *reason = code == 403   ? "Forbidden"
                         : code == 404 ? "Not Found"
                         : code == 405 ? "Method Not Allowed"
                                       : "Service Unavailable";
    mg_printf(c,
              "HTTP/1.1 %d %s\r\nContent-Type: text/plain; charset=utf-8\r\n"
              "Content-Length: %zu\r\nCache-Control: no-store\r\nConnection: close\r\n\r\n%s\n",
              code, reason, strlen(text) + 1, text);
}

static int begin_request(struct mg_connection *c) {
    nrf_viewer *v = viewer_of(c);
    if (!host_ok(v, mg_get_header(c, "Host"), mg_get_request_info(c)->server_port)) {
        send_error(c, 403, "Forbidden: the Host header must name this server and its port");
        return 403;
    }
    if (v->need_token && !token_ok(c, v)) {
        send_error(c, 403, "Forbidden: open the address nerfc printed (with its token)");
        return 403;
    }
    return 0;
}

static int log_message(const struct mg_connection *c, const char *msg) {
    (void)c, (void)msg;
    return 1; /* a bad request is the client's problem: nothing on the terminal */
}

/* GET /baked.nrf: the baked copy's file, for the page's WebGL2 renderer. It is the model's
 * picture, so like the socket it needs the page's token (in the query, or its cookie) and, when
 * the browser names one, the page's Origin; and no other origin may embed it. */
static int serve_baked(struct mg_connection *c, nrf_viewer *v, int head) {
    if (!token_ok(c, v) || !origin_ok(c)) {
        send_error(c, 403, "Forbidden: the baked copy is for the page nerfc serves (its token)");
        return 403;
    }
    pthread_mutex_lock(&v->mu);
    int state = v->bk_state;
    const unsigned char *body = v->bk_bytes; /* set once, freed only after the server stopped */
    size_t size = v->bk_n;
    pthread_mutex_unlock(&v->mu);
    if (state != BK_READY || !body) {
        if (state == BK_BAKING) {
            send_error(c, 503, "Service Unavailable: the baked copy is not ready yet");
            return 503;
        }
        send_error(c, 404, "Not Found: this viewer has no baked copy");
        return 404;
    }
    mg_printf(c,
              "HTTP/1.1 200 OK\r\nContent-Type: application/octet-stream\r\n"
              "Content-Length: %zu\r\nCache-Control: no-store\r\n"
              "X-Content-Type-Options: nosniff\r\nCross-Origin-Resource-Policy: same-origin\r\n"
              "Referrer-Policy: no-referrer\r\nConnection: close\r\n\r\n",
              size);
    if (!head) mg_write(c, body, size);
    return 200;
}

static int http_handler(struct mg_connection *c, void *data) {
    nrf_viewer *v = data;
    const struct mg_request_info *ri = mg_get_request_info(c);
    int head = !strcmp(ri->request_method, "HEAD");
    if (strcmp(ri->request_method, "GET") && !head) {
        send_error(c, 405, "Method Not Allowed");
        return 405;
    }
    const char *uri = ri->local_uri ? ri->local_uri : "";
    if (!strcmp(uri, "/baked.nrf")) return serve_baked(c, v, head);
    if (!strcmp(uri, "/")) uri = "/index.html";
    const nrf_view_asset *a = NULL;
    for (int i = 0; i < nrf_view_n_assets; i++)
        if (!strcmp(uri, nrf_view_assets[i].path)) a = &nrf_view_assets[i];
    if (!a) {
        send_error(c, 404, "Not Found");
        return 404;
    }
    /* only GET and HEAD of the embedded files: nothing over HTTP changes any state, which only
     * the WebSocket (with the token) can */
    const unsigned char *body = a->data;
    size_t size = a->size;
    if (!strcmp(a->path, "/index.html") && v->page) body = v->page, size = v->page_n;
    char cookie[128] = "";
    if (v->need_token)
        snprintf(cookie, sizeof cookie,
                 "Set-Cookie: nerfc_token=%s; Path=/; HttpOnly; SameSite=Strict\r\n", v->token);
    mg_printf(c,
              "HTTP/1.1 200 OK\r\nContent-Type: %s\r\nContent-Length: %zu\r\n"
              "Cache-Control: no-store\r\nX-Content-Type-Options: nosniff\r\n"
              "X-Frame-Options: DENY\r\nReferrer-Policy: no-referrer\r\n"
              "Content-Security-Policy: default-src 'self'; img-src 'self' blob: data:; "
              "connect-src 'self'; style-src 'self'; script-src 'self'\r\n%s"
              "Connection: close\r\n\r\n",
              a->mime, size, cookie);
    if (!head) mg_write(c, body, size);
    return 200;
}

/* ---- WebSocket ---- */

static int ws_connect(const struct mg_connection *cc, void *data) {
    nrf_viewer *v = data;
    struct mg_connection *c = (struct mg_connection *)cc;
    /* on loopback too: any page of the browser may try ws://127.0.0.1:7007/ws, but only the
     * viewer's own page can read the token (it is in that page) */
    if (!token_ok(c, v) || !origin_ok(c)) {
        send_error(c, 403, "Forbidden: only the page nerfc serves may connect (open its address)");
        return 1;
    }
    pthread_mutex_lock(&v->mu);
    int k = -1;
    for (int i = 0; i < NRF_VIEWER_MAX_CLIENTS && k < 0 && !v->quit; i++)
        if (!v->s[i].used && !v->s[i].busy) k = i;
    if (k >= 0) {
        session *s = &v->s[k];
        memset(s, 0, sizeof *s);
        s->used = 1;
        s->conn = c;
        s->gen = ++v->gen;
        s->max_res = v->o.max_res;
        v->n_clients++;
        mg_set_user_connection_data(c, s);
    }
    pthread_mutex_unlock(&v->mu);
    if (k < 0) {
        send_error(c, 503, "Too many viewers are connected (8)");
        return 1;
    }
    return 0;
}

/* {"type":"hello", scene..., "history": [[step, loss, psnr, elapsed], ...], "stats": {...}} */
static void ws_ready(struct mg_connection *c, void *data) {
    nrf_viewer *v = data;
    pthread_mutex_lock(&v->mu);
    size_t cap = strlen(v->hello) + 4096 + (size_t)v->hn * 64;
    char *buf = malloc(cap);
    if (buf) {
        size_t left = cap;
        char *p = buf;
        int n = snprintf(p, left, "{%s,\"history\":[", v->hello);
        p += n, left -= (size_t)n;
        for (int i = 0; i < v->hn && left > 128; i++) {
            n = snprintf(p, left, "%s[%.0f,%.6g,%.4g,%.3f]", i ? "," : "", (double)v->hist[i][0],
                         (double)v->hist[i][1], (double)v->hist[i][2], (double)v->hist[i][3]);
            p += n, left -= (size_t)n;
        }
        n = snprintf(p, left, "],\"baked\":{");
        p += n, left -= (size_t)n;
        n = left > 1000 ? baked_json(v, p, left - 600) : -1; /* the stats need < 600 */
        if (n > 0) p += n, left -= (size_t)n;
        n = snprintf(p, left, "},\"stats\":");
        p += n, left -= (size_t)n;
        n = stats_json(v, p, left - 2);
        p += n, left -= (size_t)n;
        snprintf(p, left, "}");
    }
    pthread_mutex_unlock(&v->mu);
    if (buf) mg_websocket_write(c, MG_WEBSOCKET_OPCODE_TEXT, buf, strlen(buf));
    free(buf);
}

static int get_floats(const cJSON *o, const char *key, float *out, int n, double lo, double hi) {
    const cJSON *a = cJSON_GetObjectItemCaseSensitive(o, key);
    if (!cJSON_IsArray(a) || cJSON_GetArraySize(a) != n) return 0;
    int i = 0;
    const cJSON *e;
    cJSON_ArrayForEach(e, a) {
        if (!cJSON_IsNumber(e) || !isfinite(e->valuedouble) || e->valuedouble < lo ||
            e->valuedouble > hi)
            return 0;
        out[i++] = (float)e->valuedouble;
    }
    return 1;
}

static int get_num(const cJSON *o, const char *key, double lo, double hi, double *out) {
    const cJSON *e = cJSON_GetObjectItemCaseSensitive(o, key);
    if (!cJSON_IsNumber(e) || !isfinite(e->valuedouble) || e->valuedouble < lo ||
        e->valuedouble > hi)
        return 0;
    *out = e->valuedouble;
    return 1;
}

/* A camera of a message; 0 when any part is missing or out of range. */
static int parse_camera(const cJSON *o, cam_req *r) {
    double fov, w, h;
    memset(r, 0, sizeof *r);
    if (!get_floats(o, "c2w", r->c2w, 12, -1e7, 1e7) || !get_num(o, "fov", 1, 179, &fov) ||
        !get_num(o, "w", 1, NRF_VIEWER_MAX_SIDE, &w) ||
        !get_num(o, "h", 1, NRF_VIEWER_MAX_SIDE, &h))
        return 0;
    double m[16];
    for (int i = 0; i < 12; i++) m[i] = r->c2w[i];
    m[12] = m[13] = m[14] = 0, m[15] = 1;
    if (nrf_check_rigid(m, 1e-3) != NRF_OK) return 0;
    r->fov = (float)fov;
    r->w = (int)w, r->h = (int)h;
    r->bg[0] = r->bg[1] = r->bg[2] = 1.0f;
    const cJSON *bg = cJSON_GetObjectItemCaseSensitive(o, "bg");
    if (bg && !get_floats(o, "bg", r->bg, 3, 0, 1)) return 0;
    const cJSON *mode = cJSON_GetObjectItemCaseSensitive(o, "mode");
    if (mode) {
        if (!cJSON_IsString(mode)) return 0;
        if (!strcmp(mode->valuestring, "rgb"))
            r->mode = 0;
        else if (!strcmp(mode->valuestring, "depth"))
            r->mode = 1;
        else if (!strcmp(mode->valuestring, "opacity"))
            r->mode = 2;
        else
            return 0;
    }
    r->moving = cJSON_IsTrue(cJSON_GetObjectItemCaseSensitive(o, "moving"));
    return 1;
}

/* Some connected page holds the pause (mu held). */
static int any_pausing(const nrf_viewer *v) {
    for (int k = 0; k < NRF_VIEWER_MAX_CLIENTS; k++)
        if (v->s[k].used && v->s[k].pausing) return 1;
    return 0;
}

/* One message from a page. Returns 0 to close the connection (malformed). */
static int handle_message(nrf_viewer *v, session *s, const char *text) {
    cJSON *o = cJSON_Parse(text);
    if (!cJSON_IsObject(o)) {
        cJSON_Delete(o);
        return 0;
    }
    const cJSON *t = cJSON_GetObjectItemCaseSensitive(o, "type");
    int ok = cJSON_IsString(t);
    const char *type = ok ? t->valuestring : "";
    cam_req r;
    double x;
    pthread_mutex_lock(&v->mu);
    if (!ok) {
    } else if (!strcmp(type, "camera")) {
        ok = parse_camera(o, &r);
        if (ok) s->cam = r, s->seq++, s->has_cam = 1;
    } else if (!strcmp(type, "still")) {
        const cJSON *f = cJSON_GetObjectItemCaseSensitive(o, "format");
        ok = parse_camera(o, &r) && get_num(o, "id", 0, 1e15, &x) &&
             (!f || (cJSON_IsString(f) &&
                     (!strcmp(f->valuestring, "png") || !strcmp(f->valuestring, "jpeg"))));
        if (ok)
            s->still = r, s->still_pending = 1, s->still_id = (long)x,
            s->still_png = f && !strcmp(f->valuestring, "png");
    } else if (!strcmp(type, "pause")) {
        /* the pages that paused hold the pause (it ends when the last of them closes); a resume
         * from any page releases it, as every page shows it paused */
        const cJSON *b = cJSON_GetObjectItemCaseSensitive(o, "value");
        ok = cJSON_IsBool(b);
        if (ok && v->training && !v->done) {
            if (cJSON_IsTrue(b))
                s->pausing = 1;
            else
                for (int k = 0; k < NRF_VIEWER_MAX_CLIENTS; k++) v->s[k].pausing = 0;
            v->paused = any_pausing(v);
            v->stats_due = 1;
        }
    } else if (!strcmp(type, "share")) {
        ok = get_num(o, "value", 0.01, 1, &x);
        if (ok) v->share = x, v->stats_due = 1;
    } else if (!strcmp(type, "renderer")) {
        /* "gpu": the page draws a moving camera from the baked copy itself (WebGL2); "server":
         * it cannot, and the frames come from here */
        const cJSON *r = cJSON_GetObjectItemCaseSensitive(o, "value");
        ok = cJSON_IsString(r) &&
             (!strcmp(r->valuestring, "gpu") || !strcmp(r->valuestring, "server"));
        if (ok) s->gl = !strcmp(r->valuestring, "gpu");
    } else if (!strcmp(type, "max_res")) { /* of this page's frames only */
        ok = get_num(o, "value", 16, NRF_VIEWER_MAX_SIDE, &x);
        if (ok) s->max_res = (int)x, s->done_full = 0;
    } /* other types: from a newer page, ignored */
    pthread_cond_broadcast(&v->cv);
    pthread_mutex_unlock(&v->mu);
    cJSON_Delete(o);
    return ok;
}

static int ws_data(struct mg_connection *c, int flags, char *data, size_t len, void *ud) {
    nrf_viewer *v = ud;
    session *s = mg_get_user_connection_data(c);
    int op = flags & 0xf;
    if (!s || op == MG_WEBSOCKET_OPCODE_CONNECTION_CLOSE) return 0;
    if (op == MG_WEBSOCKET_OPCODE_PING) {
        mg_websocket_write(c, MG_WEBSOCKET_OPCODE_PONG, data, len);
        return 1;
    }
    if (op == MG_WEBSOCKET_OPCODE_PONG) return 1;
    /* the page sends single-frame text messages of a few hundred bytes: anything else is not
     * from it */
    if (op != MG_WEBSOCKET_OPCODE_TEXT || !(flags & 0x80) || len > NRF_VIEWER_MAX_MESSAGE) return 0;
    char buf[NRF_VIEWER_MAX_MESSAGE + 1];
    memcpy(buf, data, len);
    buf[len] = 0;
    if (strlen(buf) != len) return 0;
    return handle_message(v, s, buf);
}

static void ws_close(const struct mg_connection *c, void *data) {
    nrf_viewer *v = data;
    session *s = mg_get_user_connection_data(c);
    if (!s) return;
    pthread_mutex_lock(&v->mu);
    while (s->busy) pthread_cond_wait(&v->cv, &v->mu);
    if (s->used) v->n_clients--;
    s->used = 0;
    s->conn = NULL;
    if (s->pausing) { /* its pause ends with it: a closed page cannot resume training */
        s->pausing = 0;
        v->paused = any_pausing(v);
        v->stats_due = 1;
        pthread_cond_broadcast(&v->cv);
    }
    pthread_mutex_unlock(&v->mu);
}

/* ---- start and stop ---- */

/* The part of the hello message that does not change: the scene in the dataset's frame. */
static char *make_hello(const nrf_viewer *v, const nrf_model *m, const nrf_camera *cams,
                        int n_cams) {
    size_t cap = 4096 + (size_t)n_cams * 320;
    char *buf = malloc(cap), *p = buf;
    if (!buf) return NULL;
    size_t left = cap;
    float inv[12], centre[3] = {0, 0, 0}, up[3] = {0, 0, 1};
    nrf_frame_inverse(v->frame, inv);
    nrf_frame_point(inv, centre);
    nrf_frame_dir(inv, up);
    double s = nrf_frame_scale(v->frame);
    nrf_camera intr, start;
    nrf_model_intrinsics(m, 0, 0, &intr);
    nrf_orbit_camera(m, 0, 8, intr.w, intr.h, &start);
    nrf_frame_pose(inv, start.c2w);
    float radius, elev;
    nrf_model_orbit(m, &radius, &elev);
    double fov = 2 * atan(0.5 * intr.h / intr.fy) * 180 / M_PI;
    int n = snprintf(p, left,
                     "\"type\":\"hello\",\"version\":1,\"training\":%d,\"arch\":\"%s\","
                     "\"max_res\":%d,\"max_side\":%d,\"target_fps\":%g,\"share\":%g,"
                     "\"scene\":{\"width\":%d,\"height\":%d,\"fov\":%.6g,\"radius\":%.6g,"
                     "\"near\":%.6g,\"far\":%.6g,\"centre\":",
                     v->training, m->ops->name, v->o.max_res, NRF_VIEWER_MAX_SIDE, v->o.target_fps,
                     v->o.share, intr.w, intr.h, fov, radius / s, m->near / s, m->far / s);
    p += n, left -= (size_t)n;
    add_floats(&p, &left, centre, 3);
    n = snprintf(p, left, ",\"up\":");
    p += n, left -= (size_t)n;
    add_floats(&p, &left, up, 3);
    n = snprintf(p, left, ",\"start\":");
    p += n, left -= (size_t)n;
    add_floats(&p, &left, start.c2w, 12);
    /* the similarity from these coordinates to the model's, in which the baked copy is drawn */
    n = snprintf(p, left, ",\"frame\":");
    p += n, left -= (size_t)n;
    add_floats(&p, &left, v->frame, 12);
    n = snprintf(p, left, "},\"cameras\":[");
    p += n, left -= (size_t)n;
    for (int k = 0; k < n_cams && left > 400; k++) {
        float c2w[12];
        memcpy(c2w, cams[k].c2w, sizeof c2w);
        nrf_frame_pose(inv, c2w);
        double cf = 2 * atan(0.5 * cams[k].h / cams[k].fy) * 180 / M_PI;
        n = snprintf(p, left, "%s{\"fov\":%.6g,\"aspect\":%.6g,\"c2w\":", k ? "," : "", cf,
                     (double)cams[k].w / cams[k].h);
        p += n, left -= (size_t)n;
        add_floats(&p, &left, c2w, 12);
        n = snprintf(p, left, "}");
        p += n, left -= (size_t)n;
    }
    snprintf(p, left, "]");
    return buf;
}

/* index.html with this process's token in place of its mark, which the page's script presents
 * on its WebSocket. Only this page can read it: another site's page cannot read a response of
 * this origin, and a rebound name is refused by its Host. */
static int make_page(nrf_viewer *v) {
    static const char mark[] = "{{NERFC_TOKEN}}";
    size_t m = sizeof mark - 1, t = strlen(v->token);
    for (int i = 0; i < nrf_view_n_assets; i++) {
        const nrf_view_asset *a = &nrf_view_assets[i];
        const unsigned char *at =
            strcmp(a->path, "/index.html") ? NULL : memmem(a->data, a->size, mark, m);
        if (!at) continue;
        size_t pre = (size_t)(at - a->data);
        v->page_n = a->size - m + t;
        if (!(v->page = malloc(v->page_n))) return 0;
        memcpy(v->page, a->data, pre);
        memcpy(v->page + pre, v->token, t);
        memcpy(v->page + pre + t, at + m, a->size - pre - m);
    }
    return 1;
}

/* ---- the baked copy ---- */

/* A bake on a thread of its own (detached: nrf_bake cannot be interrupted, and Ctrl-C must not
 * wait for it). g_bake_mu guards job->v, which the viewer clears when it stops first; the thread
 * then drops what it made. */
struct bake_job {
    nrf_viewer *v;
    char path[4096];
    nrf_bake_opts o;
    nrf_dataset views; /* the training views (culling, fit), or none */
    int threads;
};
static pthread_mutex_t g_bake_mu = PTHREAD_MUTEX_INITIALIZER;

static void free_model(nrf_model *m) {
    if (m) nrf_model_free(m);
    free(m);
}

/* A baked model's .nrf file in memory and the model loaded back from it: written to a temporary
 * folder and read back (the file writer only writes files). The server then renders exactly
 * what the page gets, and the copy holds only what its blocks need (a bake's buffers are sized
 * for the blocks before culling). */
static nrf_status baked_bytes(const nrf_model *bm, unsigned char **out, size_t *n,
                              nrf_model **loaded) {
    const char *tmp = getenv("TMPDIR");
    char dir[4096], path[4200];
    *out = NULL, *n = 0, *loaded = NULL;
    snprintf(dir, sizeof dir, "%s/nerfc_view_XXXXXX", tmp && tmp[0] ? tmp : "/tmp");
    if (!mkdtemp(dir))
        return nrf_fail(NRF_ERR_IO, "no temporary folder for the baked copy (%s): %s", dir,
                        strerror(errno));
    snprintf(path, sizeof path, "%s/baked.nrf", dir);
    nrf_status st = nrf_model_save(bm, path);
    char *buf = NULL;
    nrf_model *m = NULL;
    if (st == NRF_OK) st = nrf_read_file(path, NRF_MF_MAX_FILE, &buf, n);
    if (st == NRF_OK && !(m = calloc(1, sizeof *m)))
        st = nrf_fail(NRF_ERR_NOMEM, "out of memory for the baked copy");
    if (st == NRF_OK && (st = nrf_model_load(m, path, 0, 0)) != NRF_OK) free(m), m = NULL;
    unlink(path);
    rmdir(dir);
    if (st != NRF_OK) {
        free(buf);
        return st;
    }
    *out = (unsigned char *)buf, *loaded = m;
    return NRF_OK;
}

/* Bakes m (nrf_bake with o) into a baked model, as export baked does, and its file's bytes. */
static nrf_status bake_model(const nrf_model *m, const nrf_bake_opts *o, nrf_model **out,
                             unsigned char **bytes, size_t *n) {
    *out = NULL, *bytes = NULL, *n = 0;
    nrf_baked b;
    NRF_TRY(nrf_bake(m, o, &b));
    nrf_model *bm = calloc(1, sizeof *bm);
    if (!bm) {
        nrf_baked_free(&b);
        return nrf_fail(NRF_ERR_NOMEM, "out of memory for the baked copy");
    }
    nrf_status st = nrf_baked_model_from(bm, m, &b);
    if (st != NRF_OK) {
        free(bm);
        return st;
    }
    st = baked_bytes(bm, bytes, n, out);
    free_model(bm);
    return st;
}

/* Takes the baked copy over (mu held). */
static void set_baked(nrf_viewer *v, nrf_model *own, unsigned char *bytes, size_t n, double secs) {
    v->bk_own = own;
    v->bk = own ? own : v->model;
    v->bk_bytes = bytes, v->bk_n = n;
    v->bk_secs = secs;
    v->bk_state = BK_READY;
    v->bk_due = 1;
    pthread_cond_broadcast(&v->cv);
}

static void *bake_main(void *arg) {
    bake_job *j = arg;
    double t0 = nrf_now();
    nrf_model m, *bm = NULL;
    unsigned char *bytes = NULL;
    size_t n = 0;
    omp_set_num_threads(j->threads);
    nrf_status st = nrf_model_load(&m, j->path, 256, 0); /* as export baked loads it */
    if (st == NRF_OK) {
        st = bake_model(&m, &j->o, &bm, &bytes, &n);
        nrf_model_free(&m);
    }
    double secs = nrf_now() - t0;
    /* the bake's working memory (hundreds of MB at 640^3) back to the system: a viewer runs for
     * long, and freed heap is otherwise kept */
    malloc_trim(0);
    pthread_mutex_lock(&g_bake_mu);
    nrf_viewer *v = j->v;
    if (v) {
        pthread_mutex_lock(&v->mu);
        v->job = NULL;
        if (st == NRF_OK && !v->quit) {
            set_baked(v, bm, bytes, n, secs);
            const nrf_baked *b = nrf_baked_of(bm);
            nrf_log("viewer: the baked copy is ready after %.1f s (%d^3 lattice, %d blocks, "
                    "%.1f MB): moving cameras are drawn from it",
                    secs, b->res, b->nb, (double)n / 1e6);
            bm = NULL, bytes = NULL;
        } else if (st != NRF_OK) {
            snprintf(v->bk_why, sizeof v->bk_why, "%s", nrf_last_error());
            v->bk_state = BK_FAILED;
            v->bk_due = 1;
            nrf_log("viewer: no baked copy, frames stay the model's own: %s", v->bk_why);
        }
        pthread_cond_broadcast(&v->cv);
        pthread_mutex_unlock(&v->mu);
    }
    pthread_mutex_unlock(&g_bake_mu);
    free_model(bm);
    free(bytes);
    nrf_dataset_free(&j->views);
    free(j);
    return NULL;
}

void nrf_viewer_bake(nrf_viewer *v, const char *path, const nrf_bake_opts *o, nrf_dataset *views) {
    bake_job *j = calloc(1, sizeof *j);
    const char *why = NULL;
    if (!j || strlen(path) >= sizeof j->path) why = "out of memory (or a path too long)";
    if (!why) {
        snprintf(j->path, sizeof j->path, "%s", path);
        j->threads = v->o.threads > 0 ? v->o.threads : v->ncores;
        j->o = *o;
        if (views) j->views = *views, memset(views, 0, sizeof *views);
        j->o.cams = j->views.cams, j->o.ncams = j->views.n;
        j->o.fit_ds = j->views.n > 0 ? &j->views : NULL;
        if (j->views.n <= 0) j->o.cull = 0, j->o.fit_seconds = 0; /* no views: all blocks stay */
    } else if (views) {
        nrf_dataset_free(views);
    }
    pthread_mutex_lock(&g_bake_mu);
    pthread_mutex_lock(&v->mu);
    if (!why && v->bk_state != BK_NONE) why = "the viewer has a baked copy already";
    pthread_t th;
    pthread_attr_t at;
    if (!why) {
        j->v = v;
        v->job = j;
        v->bk_state = BK_BAKING;
        v->bk_due = 1;
        pthread_attr_init(&at);
        pthread_attr_setdetachstate(&at, PTHREAD_CREATE_DETACHED);
        if (pthread_create(&th, &at, bake_main, j) != 0) {
            why = "cannot start a thread";
            v->job = NULL;
            v->bk_state = BK_NONE;
        }
        pthread_attr_destroy(&at);
    }
    pthread_mutex_unlock(&v->mu);
    pthread_mutex_unlock(&g_bake_mu);
    if (why) {
        nrf_log("viewer: no baked copy, frames stay the model's own: %s", why);
        if (j) nrf_dataset_free(&j->views);
        free(j);
    }
}

nrf_status nrf_viewer_use_baked(nrf_viewer *v, const char *path) {
    nrf_model *own = NULL;
    const nrf_model *bm = v->model;
    if (!nrf_baked_of(v->model)) { /* the model's own frames, with a baked copy beside */
        if (!(own = calloc(1, sizeof *own)))
            return nrf_fail(NRF_ERR_NOMEM, "out of memory for the baked copy");
        nrf_status st = nrf_model_load(own, path, 0, 0);
        if (st != NRF_OK) {
            free(own);
            return st;
        }
        bm = own;
        float id[12];
        nrf_frame_identity(id);
        const float *f = own->has_frame ? own->frame : id;
        double d = 0;
        for (int i = 0; i < 12; i++) d = fmax(d, fabs((double)f[i] - v->frame[i]));
        if (!nrf_baked_of(own))
            st = nrf_fail(NRF_ERR_ARG,
                          "%s is a model of the '%s' architecture, not a baked asset (nerfc "
                          "export baked writes one)",
                          path, own->ops->name);
        else if (d > 1e-4 * (1 + nrf_frame_scale(v->frame)))
            st = nrf_fail(NRF_ERR_ARG,
                          "%s: its scene frame is not the model's (baked from a model of "
                          "another capture?)",
                          path);
        if (st != NRF_OK) {
            free_model(own);
            return st;
        }
    }
    char *bytes = NULL;
    size_t n = 0;
    nrf_status st = nrf_read_file(path, NRF_MF_MAX_FILE, &bytes, &n);
    if (st != NRF_OK) {
        free_model(own);
        return st;
    }
    pthread_mutex_lock(&v->mu);
    if (v->bk_state != BK_NONE) {
        pthread_mutex_unlock(&v->mu);
        free_model(own);
        free(bytes);
        return nrf_fail(NRF_ERR_STATE, "the viewer has a baked copy already");
    }
    set_baked(v, own, (unsigned char *)bytes, n, 0);
    const nrf_baked *b = nrf_baked_of(bm);
    nrf_log("viewer: moving cameras are drawn from the baked copy %s (%d^3 lattice, %d blocks)",
            path, b->res, b->nb);
    pthread_mutex_unlock(&v->mu);
    return NRF_OK;
}

void nrf_viewer_stop(nrf_viewer *v) {
    if (!v) return;
    pthread_mutex_lock(&g_bake_mu); /* a bake still running drops its result */
    if (v->job) v->job->v = NULL;
    v->job = NULL;
    pthread_mutex_unlock(&g_bake_mu);
    pthread_mutex_lock(&v->mu);
    v->quit = 1;
    pthread_cond_broadcast(&v->cv);
    pthread_mutex_unlock(&v->mu);
    if (v->worker_on) pthread_join(v->worker, NULL);
    if (v->ctx) mg_stop(v->ctx);
    if (v->lib_on) mg_exit_library();
    free_model(v->bk_own);
    free(v->bk_bytes);
    for (int i = 0; i < v->n_snap; i++) nrf_model_free(&v->snap[i]);
    pthread_mutex_destroy(&v->mu);
    pthread_cond_destroy(&v->cv);
    free(v->hello);
    free(v->page);
    free(v);
}

nrf_status nrf_viewer_start(nrf_viewer **out, const nrf_viewer_opts *o, nrf_model *model,
                            int training, const nrf_camera *cams, int n_cams, volatile int *stop,
                            char *url, size_t url_cap) {
    *out = NULL;
    if (strlen(o->host) > 200 || strchr(o->host, ' ') || strchr(o->host, ','))
        return nrf_fail(NRF_ERR_ARG, "--host: '%s' is not a host name or address", o->host);
    nrf_viewer *v = calloc(1, sizeof *v);
    if (!v) return nrf_fail(NRF_ERR_NOMEM, "out of memory for the viewer");
    pthread_mutex_init(&v->mu, NULL);
    pthread_cond_init(&v->cv, NULL);
    v->o = *o;
    v->o.max_res = clampi(o->max_res, 16, NRF_VIEWER_MAX_SIDE);
    v->training = training;
    v->model = model;
    v->stop = stop;
    v->share = o->share;
    v->front = v->reading = v->writing = -1;
    v->ncores = omp_get_max_threads();
    v->train_full = v->ncores;
    v->rps = 0;
    v->hist_every = 0.2;
    v->hist_last = -1e9;
    v->prog.eta = -1;
    v->need_token = !binds_loopback(o->host);
    v->any_host = !strcmp(o->host, "0.0.0.0") || !strcmp(o->host, "::") || !strcmp(o->host, "[::]");
    snprintf(v->host, sizeof v->host, strchr(o->host, ':') && o->host[0] != '[' ? "[%s]" : "%s",
             o->host);
    if (model->has_frame)
        memcpy(v->frame, model->frame, sizeof v->frame);
    else
        nrf_frame_identity(v->frame);
    v->near = model->near, v->far = model->far;
    nrf_status st = NRF_OK;
    if (!random_token(v->token)) st = nrf_fail(NRF_ERR_IO, "no random token: /dev/urandom");
    if (st == NRF_OK && !make_page(v)) st = nrf_fail(NRF_ERR_NOMEM, "out of memory for the viewer");
    if (st == NRF_OK && training) { /* the two snapshots the renderer reads */
        nrf_model_geom g = nrf_model_geom_make(model->near, model->far, model->aabb, 256, 0);
        g.n_images = model->n_images;
        for (int i = 0; i < 2 && st == NRF_OK; i++) {
            st = nrf_model_create(&v->snap[i], &model->cfg, &g, 0);
            if (st == NRF_OK) {
                v->n_snap++;
                v->snap[i].views = model->views;
                memcpy(v->snap[i].frame, model->frame, sizeof model->frame);
                v->snap[i].has_frame = model->has_frame;
            }
        }
    }
    if (st == NRF_OK && !(v->hello = make_hello(v, model, cams, n_cams)))
        st = nrf_fail(NRF_ERR_NOMEM, "out of memory for the viewer");
    if (st == NRF_OK) {
        char ports[256];
        int v6 = strchr(o->host, ':') != NULL;
        snprintf(ports, sizeof ports, v6 ? "[%s]:%d" : "%s:%d", o->host, o->port);
        if (!strcmp(o->host, "[::1]")) snprintf(ports, sizeof ports, "[::1]:%d", o->port);
        const char *options[] = {"listening_ports",
                                 ports,
                                 "num_threads",
                                 "16",
                                 "max_request_size",
                                 "8192",
                                 "request_timeout_ms",
                                 "10000",
                                 "keep_alive_timeout_ms",
                                 "2000",
                                 "enable_websocket_ping_pong",
                                 "yes",
                                 "websocket_timeout_ms",
                                 "30000",
                                 "listen_backlog",
                                 "64",
                                 NULL};
        struct mg_callbacks cb;
        memset(&cb, 0, sizeof cb);
        cb.begin_request = begin_request;
        cb.log_message = log_message;
        v->lib_on = mg_init_library(MG_FEATURES_WEBSOCKET) != 0;
        v->ctx = mg_start(&cb, v, options);
        if (!v->ctx)
            st = nrf_fail(NRF_ERR_IO,
                          "cannot serve on %s (is the port in use, or the address "
                          "not this machine's?)",
                          ports);
    }
    if (st == NRF_OK) {
        mg_set_request_handler(v->ctx, "/", http_handler, v);
        mg_set_websocket_handler(v->ctx, "/ws", ws_connect, ws_ready, ws_data, ws_close, v);
        struct mg_server_port sp[4];
        int np = mg_get_server_ports(v->ctx, 4, sp);
        int port = np > 0 ? sp[0].port : o->port;
        const char *shown =
            !strcmp(o->host, "0.0.0.0") || !strcmp(o->host, "::") ? "127.0.0.1" : o->host;
        int br = strchr(shown, ':') && shown[0] != '[';
        snprintf(url, url_cap, "http://%s%s%s:%d/%s%s", br ? "[" : "", shown, br ? "]" : "", port,
                 v->need_token ? "?token=" : "", v->need_token ? v->token : "");
        if (pthread_create(&v->worker, NULL, worker_main, v) != 0)
            st = nrf_fail(NRF_ERR_STATE, "cannot start the viewer's renderer thread");
        else
            v->worker_on = 1;
    }
    if (st != NRF_OK) {
        nrf_viewer_stop(v);
        return st;
    }
    *out = v;
    return NRF_OK;
}
