#include "core/dist.h"

#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

void nrf_dist_split(size_t n, int rank, size_t *lo, size_t *hi) {
    size_t N = (size_t)nrf_dist_size(), r = (size_t)rank;
    *lo = n / N * r + (r < n % N ? r : n % N);
    *hi = *lo + n / N + (r < n % N);
}

/* --- what rank 0 says for every rank ------------------------------------------------------ */

static char g_quiet_msg[512]; /* the failure rank 0 reports; "" when none */

/* Fails with msg; quiet: rank 0 reports it for the whole job. */
static nrf_status fail_shared(nrf_status s, const char *msg, int quiet) {
    nrf_fail(s, "%s", msg);
    snprintf(g_quiet_msg, sizeof g_quiet_msg, "%s", quiet ? nrf_last_error() : "");
    return s;
}

int nrf_dist_quiet(void) {
    return g_quiet_msg[0] && !strcmp(g_quiet_msg, nrf_last_error());
}

/* --- items to agree on -------------------------------------------------------------------- */

void nrf_dist_items_init(nrf_dist_items *l) {
    memset(l, 0, sizeof *l);
}

void nrf_dist_items_free(nrf_dist_items *l) {
    free(l->v);
    memset(l, 0, sizeof *l);
}

void nrf_dist_items_add(nrf_dist_items *l, const void *bytes, size_t n, const char *shown,
                        const char *what, ...) {
    if (l->oom) return;
    if (l->n == l->cap) {
        int cap = l->cap ? 2 * l->cap : 64;
        nrf_dist_item *v = realloc(l->v, sizeof *v * (size_t)cap);
        if (!v) {
            l->oom = 1;
            return;
        }
        l->v = v, l->cap = cap;
    }
    nrf_dist_item *it = &l->v[l->n++];
    memset(it, 0, sizeof *it);
    va_list ap;
    va_start(ap, what);
    vsnprintf(it->what, sizeof it->what, what, ap);
    va_end(ap);
    snprintf(it->shown, sizeof it->shown, "%s", shown ? shown : "");
    nrf_sha256(bytes, n, it->digest);
}

#ifndef NRF_HAVE_MPI

#include <time.h>

/* A job of one: nothing travels. A launcher's job of several processes is refused: each would
 * run the whole command alone, into the same outputs. */
nrf_status nrf_dist_init(int *argc, char ***argv) {
    (void)argc, (void)argv;
    static const char *const sizes[] = {"OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "MPI_LOCALNRANKS"};
    static const char *const ranks[] = {"OMPI_COMM_WORLD_RANK", "PMI_RANK", "PMIX_RANK"};
    const char *name = NULL;
    long size = 0, rank = 0;
    for (size_t i = 0; i < sizeof ranks / sizeof *ranks && !rank; i++) {
        const char *v = getenv(ranks[i]);
        if (v && atol(v) > 0) rank = atol(v);
    }
    for (size_t i = 0; i < sizeof sizes / sizeof *sizes && !name; i++) {
        const char *v = getenv(sizes[i]);
        if (v && atol(v) > 1) name = sizes[i], size = atol(v);
    }
    if (!name && !rank) return NRF_OK;
    char msg[512];
    if (name)
        snprintf(
            msg, sizeof msg,
            "this nerfc is built without MPI, but the launcher started %ld processes (%s=%ld), "
            "which would each run the whole command alone into the same outputs: rebuild "
            "with MPI (libopenmpi-dev) or start one process",
            size, name, size);
    else
        snprintf(msg, sizeof msg,
                 "this nerfc is built without MPI, but the launcher started it as rank %ld of a "
                 "job: rebuild with MPI (libopenmpi-dev) or start one process",
                 rank);
    if (rank > 0) {
        /* rank 0 says it; give its line time to get out before the launcher ends the job */
        struct timespec ts = {1, 0};
        nanosleep(&ts, NULL);
    }
    return fail_shared(NRF_ERR_STATE, msg, rank > 0);
}
void nrf_dist_finalize(void) {}
int nrf_dist_rank(void) {
    return 0;
}
int nrf_dist_size(void) {
    return 1;
}
int nrf_dist_compiled(void) {
    return 0;
}
const char *nrf_dist_host(int rank) {
    (void)rank;
    return "localhost";
}
nrf_status nrf_dist_sum(double *v, int n) {
    (void)v, (void)n;
    return NRF_OK;
}
nrf_status nrf_dist_barrier(void) {
    return NRF_OK;
}
nrf_status nrf_dist_bcast(void *buf, size_t bytes, int root) {
    (void)buf, (void)bytes, (void)root;
    return NRF_OK;
}
nrf_status nrf_dist_reduce_scatter(float *buf, size_t n, const double *w) {
    if (w[0] != 1.0)
        for (size_t i = 0; i < n; i++) buf[i] *= (float)w[0];
    return NRF_OK;
}
nrf_status nrf_dist_allgather(float *buf, size_t n) {
    (void)buf, (void)n;
    return NRF_OK;
}
nrf_status nrf_dist_allgather_i32(int *buf, size_t n) {
    (void)buf, (void)n;
    return NRF_OK;
}
nrf_status nrf_dist_gather0(float *buf, size_t n) {
    (void)buf, (void)n;
    return NRF_OK;
}
nrf_status nrf_dist_send(const void *buf, size_t bytes, int dst, int tag) {
    (void)buf, (void)bytes, (void)tag;
    return nrf_fail(NRF_ERR_STATE, "no rank %d in a job of one", dst);
}
nrf_status nrf_dist_recv(void *buf, size_t bytes, int src, int tag) {
    (void)buf, (void)bytes, (void)tag;
    return nrf_fail(NRF_ERR_STATE, "no rank %d in a job of one", src);
}
void nrf_dist_traffic(double *wait_seconds, double *bytes_sent) {
    *wait_seconds = *bytes_sent = 0;
}
nrf_status nrf_dist_agree(const nrf_dist_items *l, const char *cmd) {
    (void)cmd;
    if (l->oom) return nrf_fail(NRF_ERR_NOMEM, "out of memory for the digests of the job");
    return NRF_OK;
}

#else

#include "core/log.h"

#include <limits.h>
#include <mpi.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include <unistd.h>

enum {
    TAG_SUM = 1,
    TAG_RS,
    TAG_AG,
    TAG_G0,
    TAG_BCAST,
    TAG_HOST,
    TAG_FIN,
    TAG_AGREE,
    TAG_AGREE_LIST,
    TAG_USER = 64
};

static int g_on, g_rank, g_size = 1;
static char (*g_hosts)[MPI_MAX_PROCESSOR_NAME];
static double g_timeout = 20.0;
static MPI_Request *g_req;
static int *g_peer;
static float *g_rbuf;
static size_t g_rcap;
static double g_wait_s, g_sent; /* seconds waiting on messages, bytes sent */

static int isend(const void *buf, int count, MPI_Datatype type, int dst, int tag, MPI_Comm comm,
                 MPI_Request *req) {
    int sz = 0;
    MPI_Type_size(type, &sz);
    g_sent += (double)count * sz;
    return MPI_Isend(buf, count, type, dst, tag, comm, req);
}

void nrf_dist_traffic(double *wait_seconds, double *bytes_sent) {
    *wait_seconds = g_wait_s;
    *bytes_sent = g_sent;
}

int nrf_dist_rank(void) {
    return g_rank;
}
int nrf_dist_size(void) {
    return g_size;
}
int nrf_dist_compiled(void) {
    return 1;
}
const char *nrf_dist_host(int rank) {
    if (!g_hosts) return "localhost";
    return rank >= 0 && rank < g_size && g_hosts[rank][0] ? g_hosts[rank] : "host unknown";
}

/* An MPI call failed: one line, and the job ends (a collective cannot be half done). */
static void die(const char *what, int err) {
    char msg[MPI_MAX_ERROR_STRING] = "";
    int len = 0;
    MPI_Error_string(err, msg, &len);
    fprintf(stderr, "nerfc: rank %d (%s): %s failed: %s; ending the job\n", g_rank,
            nrf_dist_host(g_rank), what, msg);
    fflush(stderr);
    MPI_Abort(MPI_COMM_WORLD, 3);
    _exit(3);
}

/* Waits for n requests, each with a peer, under the deadline. */
static nrf_status wait_all(int n, const char *what) {
    double t0 = nrf_now(), last = t0, waited = 0;
    long spins = 0;
    for (;;) {
        int done = 0, e = MPI_Testall(n, g_req, &done, MPI_STATUSES_IGNORE);
        if (e != MPI_SUCCESS) die(what, e);
        if (done) {
            g_wait_s += nrf_now() - t0;
            return NRF_OK;
        }
        double now = nrf_now(), gap = now - last;
        last = now;
        if (gap < 1.0) waited += gap; /* a longer gap: this process was stopped itself */
        if (waited > g_timeout) {
            int peer = -1;
            for (int i = 0; i < n && peer < 0; i++) {
                int flag = 1;
                MPI_Request_get_status(g_req[i], &flag, MPI_STATUS_IGNORE);
                if (!flag) peer = g_peer[i];
            }
            fprintf(stderr,
                    "nerfc: rank %d (%s): no answer from rank %d (%s) for %.0f s in %s; ending "
                    "the job\n",
                    g_rank, nrf_dist_host(g_rank), peer, nrf_dist_host(peer), waited, what);
            fflush(stderr);
            MPI_Abort(MPI_COMM_WORLD, 4);
            _exit(4);
        }
        if (++spins > 2000) {
            struct timespec ts = {0, 20000};
            nanosleep(&ts, NULL);
        }
    }
}

static nrf_status check_count(size_t n) {
    if (n > (size_t)INT_MAX) return nrf_fail(NRF_ERR_LIMIT, "message of %zu items: over 2^31", n);
    return NRF_OK;
}

static void post(int i, int e, int peer, const char *what) {
    if (e != MPI_SUCCESS) die(what, e);
    g_peer[i] = peer;
}

/* The deadline of the calls that cannot wait under wait_all (MPI_Init_thread, MPI_Finalize): a
 * thread that ends the process when the call has not returned in time. */
static pthread_mutex_t g_wd_mu = PTHREAD_MUTEX_INITIALIZER;
static pthread_cond_t g_wd_cv;
static pthread_t g_wd;
static int g_wd_on;
static const char *g_wd_what;

static void *watchdog(void *arg) {
    (void)arg;
    double last = nrf_now(), waited = 0;
    pthread_mutex_lock(&g_wd_mu);
    while (g_wd_on) {
        struct timespec ts;
        clock_gettime(CLOCK_MONOTONIC, &ts);
        ts.tv_nsec += 50 * 1000 * 1000;
        if (ts.tv_nsec >= 1000000000L) ts.tv_sec++, ts.tv_nsec -= 1000000000L;
        pthread_cond_timedwait(&g_wd_cv, &g_wd_mu, &ts);
        double now = nrf_now(), gap = now - last;
        last = now;
        if (gap < 1.0) waited += gap; /* a longer gap: this process was stopped itself */
        if (g_wd_on && waited > g_timeout) {
            char host[256] = "localhost";
            gethostname(host, sizeof host - 1);
            fprintf(stderr,
                    "nerfc: rank %d (%s): %s did not finish in %.0f s (a rank of the job did not "
                    "start it, or does not answer); ending the job\n",
                    g_rank, host, g_wd_what, waited);
            fflush(stderr);
            _exit(4);
        }
    }
    pthread_mutex_unlock(&g_wd_mu);
    return NULL;
}

static void wd_arm(const char *what) {
    g_wd_what = what;
    g_wd_on = 1;
    pthread_condattr_t ca;
    pthread_condattr_init(&ca);
    pthread_condattr_setclock(&ca, CLOCK_MONOTONIC);
    pthread_cond_init(&g_wd_cv, &ca);
    pthread_condattr_destroy(&ca);
    if (pthread_create(&g_wd, NULL, watchdog, NULL) != 0) g_wd_on = 0; /* no deadline then */
}

static void wd_disarm(void) {
    if (!g_wd_on) return;
    pthread_mutex_lock(&g_wd_mu);
    g_wd_on = 0;
    pthread_cond_signal(&g_wd_cv);
    pthread_mutex_unlock(&g_wd_mu);
    pthread_join(g_wd, NULL);
    pthread_cond_destroy(&g_wd_cv);
}

/* Every rank sends bytes[n] to every other, which receive them into all + r * n (own slot
 * untouched), under the deadline. */
static nrf_status exchange(const void *bytes, void *all, int n, int tag, const char *what) {
    int k = 0;
    for (int i = 0; i < g_size; i++) {
        if (i == g_rank) continue;
        post(k,
             MPI_Irecv((char *)all + (size_t)i * n, n, MPI_BYTE, i, tag, MPI_COMM_WORLD, &g_req[k]),
             i, what);
        k++;
        post(k, isend(bytes, n, MPI_BYTE, i, tag, MPI_COMM_WORLD, &g_req[k]), i, what);
        k++;
    }
    return wait_all(k, what);
}

nrf_status nrf_dist_init(int *argc, char ***argv) {
    /* started by a launcher: Open MPI's mpirun, or PMI/PMIx (srun, other MPIs) */
    if (!getenv("OMPI_COMM_WORLD_SIZE") && !getenv("PMIX_RANK") && !getenv("PMI_RANK") &&
        !getenv("PMI_SIZE"))
        return NRF_OK;
    const char *t = getenv("NRF_DIST_TIMEOUT");
    if (t && atof(t) > 0) g_timeout = atof(t);
    static const char *const ranks[] = {"OMPI_COMM_WORLD_RANK", "PMIX_RANK", "PMI_RANK"};
    for (size_t i = 0; i < sizeof ranks / sizeof *ranks; i++)
        if (getenv(ranks[i])) {
            g_rank = atoi(getenv(ranks[i])); /* for the watchdog's line, until MPI says */
            break;
        }
    int provided = 0;
    wd_arm("joining the job (MPI_Init)");
    int e = MPI_Init_thread(argc, argv, MPI_THREAD_FUNNELED, &provided);
    wd_disarm();
    if (e != MPI_SUCCESS) return nrf_fail(NRF_ERR_STATE, "MPI_Init failed");
    MPI_Comm_set_errhandler(MPI_COMM_WORLD, MPI_ERRORS_RETURN);
    MPI_Comm_rank(MPI_COMM_WORLD, &g_rank);
    MPI_Comm_size(MPI_COMM_WORLD, &g_size);
    g_hosts = calloc((size_t)g_size, sizeof *g_hosts);
    g_req = malloc(sizeof(MPI_Request) * 2 * (size_t)g_size);
    g_peer = malloc(sizeof(int) * 2 * (size_t)g_size);
    if (!g_hosts || !g_req || !g_peer) return nrf_fail(NRF_ERR_NOMEM, "out of memory for MPI");
    int len = 0;
    MPI_Get_processor_name(g_hosts[g_rank], &len);
    g_hosts[g_rank][MPI_MAX_PROCESSOR_NAME - 1] = 0;
    NRF_TRY(exchange(g_hosts[g_rank], g_hosts, MPI_MAX_PROCESSOR_NAME, TAG_HOST,
                     "exchanging host names"));
    for (int i = 0; i < g_size; i++) g_hosts[i][MPI_MAX_PROCESSOR_NAME - 1] = 0;
    g_on = 1;
    if (g_rank > 0) nrf_log_mute(1); /* one voice: rank 0's */
    return NRF_OK;
}

void nrf_dist_finalize(void) {
    if (!g_on) return;
    char none = 0, *all = malloc((size_t)g_size);
    /* every rank is here before any leaves: a rank that never comes ends the job in time */
    if (all) exchange(&none, all, 1, TAG_FIN, "leaving the job");
    free(all);
    wd_arm("leaving the job (MPI_Finalize)");
    MPI_Finalize();
    wd_disarm();
    g_on = 0;
}

static nrf_status grow(size_t n) {
    if (n <= g_rcap) return NRF_OK;
    float *p = realloc(g_rbuf, sizeof(float) * n);
    if (!p) return nrf_fail(NRF_ERR_NOMEM, "out of memory for %zu received values", n);
    g_rbuf = p, g_rcap = n;
    return NRF_OK;
}

nrf_status nrf_dist_sum(double *v, int n) {
    if (g_size == 1 || n <= 0) return NRF_OK;
    double *all = malloc(sizeof(double) * (size_t)n * (size_t)g_size);
    if (!all) return nrf_fail(NRF_ERR_NOMEM, "out of memory");
    int k = 0;
    for (int i = 0; i < g_size; i++) {
        if (i == g_rank) continue;
        post(k,
             MPI_Irecv(all + (size_t)i * n, n, MPI_DOUBLE, i, TAG_SUM, MPI_COMM_WORLD, &g_req[k]),
             i, "a sum");
        k++;
        post(k, isend(v, n, MPI_DOUBLE, i, TAG_SUM, MPI_COMM_WORLD, &g_req[k]), i, "a sum");
        k++;
    }
    nrf_status s = wait_all(k, "a sum");
    memcpy(all + (size_t)g_rank * n, v, sizeof(double) * (size_t)n);
    for (int j = 0; j < n; j++) {
        double acc = 0;
        for (int i = 0; i < g_size; i++) acc += all[(size_t)i * n + j];
        v[j] = acc;
    }
    free(all);
    return s;
}

nrf_status nrf_dist_barrier(void) {
    double x = 0;
    return nrf_dist_sum(&x, 1);
}

/* Large transfers in pieces under INT_MAX bytes. */
#define PIECE ((size_t)1 << 30)

nrf_status nrf_dist_bcast(void *buf, size_t bytes, int root) {
    if (g_size == 1) return NRF_OK;
    for (size_t o = 0; o < bytes || (bytes == 0 && o == 0); o += PIECE) {
        int c = (int)(bytes - o < PIECE ? bytes - o : PIECE), k = 0;
        if (g_rank == root) {
            for (int i = 0; i < g_size; i++)
                if (i != root)
                    post(k,
                         isend((char *)buf + o, c, MPI_BYTE, i, TAG_BCAST, MPI_COMM_WORLD,
                               &g_req[k]),
                         i, "a broadcast"),
                        k++;
        } else {
            post(
                k,
                MPI_Irecv((char *)buf + o, c, MPI_BYTE, root, TAG_BCAST, MPI_COMM_WORLD, &g_req[k]),
                root, "a broadcast");
            k++;
        }
        NRF_TRY(wait_all(k, "a broadcast"));
        if (bytes == 0) break;
    }
    return NRF_OK;
}

nrf_status nrf_dist_reduce_scatter(float *buf, size_t n, const double *w) {
    if (g_size == 1) {
        for (size_t i = 0; w[0] != 1.0 && i < n; i++) buf[i] *= (float)w[0];
        return NRF_OK;
    }
    size_t lo, hi;
    nrf_dist_split(n, g_rank, &lo, &hi);
    size_t c = hi - lo;
    NRF_TRY(check_count(n / (size_t)g_size + 1));
    NRF_TRY(grow(c * (size_t)g_size));
    int k = 0;
    for (int i = 0; i < g_size; i++) {
        if (i == g_rank) continue;
        size_t l2, h2;
        nrf_dist_split(n, i, &l2, &h2);
        post(k,
             MPI_Irecv(g_rbuf + (size_t)i * c, (int)c, MPI_FLOAT, i, TAG_RS, MPI_COMM_WORLD,
                       &g_req[k]),
             i, "the gradient sum");
        k++;
        post(k, isend(buf + l2, (int)(h2 - l2), MPI_FLOAT, i, TAG_RS, MPI_COMM_WORLD, &g_req[k]), i,
             "the gradient sum");
        k++;
    }
    NRF_TRY(wait_all(k, "the gradient sum"));
    float *own = buf + lo;
    const float *rb = g_rbuf;
    int N = g_size, me = g_rank;
#pragma omp parallel for schedule(static) if (c > 65536)
    for (size_t j = 0; j < c; j++) {
        float acc = 0.0f;
        for (int i = 0; i < N; i++) acc += (float)w[i] * (i == me ? own[j] : rb[(size_t)i * c + j]);
        own[j] = acc;
    }
    return NRF_OK;
}

static nrf_status allgather(void *buf, size_t n, size_t esz, const char *what) {
    if (g_size == 1) return NRF_OK;
    NRF_TRY(check_count((n / (size_t)g_size + 1) * esz));
    size_t lo, hi;
    nrf_dist_split(n, g_rank, &lo, &hi);
    char *b = buf;
    int k = 0;
    for (int i = 0; i < g_size; i++) {
        if (i == g_rank) continue;
        size_t l2, h2;
        nrf_dist_split(n, i, &l2, &h2);
        post(k,
             MPI_Irecv(b + l2 * esz, (int)((h2 - l2) * esz), MPI_BYTE, i, TAG_AG, MPI_COMM_WORLD,
                       &g_req[k]),
             i, what);
        k++;
        post(k,
             isend(b + lo * esz, (int)((hi - lo) * esz), MPI_BYTE, i, TAG_AG, MPI_COMM_WORLD,
                   &g_req[k]),
             i, what);
        k++;
    }
    return wait_all(k, what);
}

nrf_status nrf_dist_allgather(float *buf, size_t n) {
    return allgather(buf, n, sizeof(float), "sharing the parameters");
}

nrf_status nrf_dist_allgather_i32(int *buf, size_t n) {
    return allgather(buf, n, sizeof(int), "sharing the sample counts");
}

nrf_status nrf_dist_gather0(float *buf, size_t n) {
    if (g_size == 1) return NRF_OK;
    NRF_TRY(check_count(n / (size_t)g_size + 1));
    size_t lo, hi;
    nrf_dist_split(n, g_rank, &lo, &hi);
    int k = 0;
    if (g_rank == 0) {
        for (int i = 1; i < g_size; i++) {
            size_t l2, h2;
            nrf_dist_split(n, i, &l2, &h2);
            post(k,
                 MPI_Irecv(buf + l2, (int)(h2 - l2), MPI_FLOAT, i, TAG_G0, MPI_COMM_WORLD,
                           &g_req[k]),
                 i, "gathering the optimiser state");
            k++;
        }
    } else {
        post(k, isend(buf + lo, (int)(hi - lo), MPI_FLOAT, 0, TAG_G0, MPI_COMM_WORLD, &g_req[k]), 0,
             "gathering the optimiser state");
        k++;
    }
    return wait_all(k, "gathering the optimiser state");
}

static nrf_status p2p(void *buf, size_t bytes, int peer, int tag, int send) {
    if (peer < 0 || peer >= g_size || peer == g_rank)
        return nrf_fail(NRF_ERR_ARG, "no rank %d to exchange with", peer);
    const char *what = send ? "sending results" : "receiving results";
    for (size_t o = 0; o < bytes || (bytes == 0 && o == 0); o += PIECE) {
        int c = (int)(bytes - o < PIECE ? bytes - o : PIECE);
        int e = send ? isend((char *)buf + o, c, MPI_BYTE, peer, TAG_USER + tag, MPI_COMM_WORLD,
                             &g_req[0])
                     : MPI_Irecv((char *)buf + o, c, MPI_BYTE, peer, TAG_USER + tag, MPI_COMM_WORLD,
                                 &g_req[0]);
        post(0, e, peer, what);
        NRF_TRY(wait_all(1, what));
        if (bytes == 0) break;
    }
    return NRF_OK;
}

nrf_status nrf_dist_send(const void *buf, size_t bytes, int dst, int tag) {
    return p2p((void *)buf, bytes, dst, tag, 1);
}
nrf_status nrf_dist_recv(void *buf, size_t bytes, int src, int tag) {
    return p2p(buf, bytes, src, tag, 0);
}

/* The digest of the whole list: what every item is and its digest (not what is shown). */
static void items_digest(const nrf_dist_items *l, uint8_t out[NRF_DIGEST_BYTES]) {
    nrf_sha256_ctx s;
    nrf_sha256_init(&s);
    int64_t n = l->n;
    nrf_sha256_update(&s, &n, sizeof n);
    for (int i = 0; i < l->n; i++) {
        nrf_sha256_update(&s, l->v[i].what, strlen(l->v[i].what) + 1);
        nrf_sha256_update(&s, l->v[i].digest, NRF_DIGEST_BYTES);
    }
    nrf_sha256_final(&s, out);
}

/* The line for the first item where a (rank 0's) and b (rank r's) differ. */
static void describe(char *msg, size_t cap, const nrf_dist_items *a, const nrf_dist_item *b, int nb,
                     int r, const char *host0, const char *hostr, int others) {
    int i = 0;
    while (i < a->n && i < nb && !strcmp(a->v[i].what, b[i].what) &&
           !memcmp(a->v[i].digest, b[i].digest, NRF_DIGEST_BYTES))
        i++;
    int n = snprintf(msg, cap, "ranks 0 (%s) and %d (%s) differ in ", host0, r, hostr);
    size_t k = n > 0 && (size_t)n < cap ? (size_t)n : cap - 1;
    if (i < a->n && i < nb && !strcmp(a->v[i].what, b[i].what)) {
        const nrf_dist_item *x = &a->v[i], *y = &b[i];
        if (x->shown[0] || y->shown[0])
            snprintf(msg + k, cap - k, "%s (%s on rank 0, %s on rank %d)", x->what, x->shown,
                     y->shown, r);
        else
            snprintf(msg + k, cap - k, "%s", x->what);
    } else if (i < a->n && i < nb) {
        snprintf(msg + k, cap - k, "what they compare (%s on rank 0, %s on rank %d)", a->v[i].what,
                 b[i].what, r);
    } else {
        snprintf(msg + k, cap - k, "what they compare (%d items on rank 0, %d on rank %d)", a->n,
                 nb, r);
    }
    if (others > 0) {
        k = strlen(msg);
        snprintf(msg + k, cap - k, "; %d more rank%s differ%s from rank 0", others,
                 others == 1 ? "" : "s", others == 1 ? "s" : "");
    }
}

/* The most items whose list travels in one message. */
#define AGREE_MAX_ITEMS ((int)(INT_MAX / sizeof(nrf_dist_item)))

nrf_status nrf_dist_agree(const nrf_dist_items *l, const char *cmd) {
    if (l->oom) return nrf_fail(NRF_ERR_NOMEM, "out of memory for the digests of the job");
    if (g_size == 1) return NRF_OK;
    typedef struct {
        uint8_t d[NRF_DIGEST_BYTES];
        int64_t n;
    } head;
    head mine, *all = calloc((size_t)g_size, sizeof *all);
    if (!all) return nrf_fail(NRF_ERR_NOMEM, "out of memory");
    memset(&mine, 0, sizeof mine);
    items_digest(l, mine.d);
    mine.n = l->n;
    const char *what = "comparing the configuration and data";
    nrf_status st = exchange(&mine, all, (int)sizeof mine, TAG_AGREE, what);
    if (st != NRF_OK) {
        free(all);
        return st;
    }
    all[g_rank] = mine;
    /* every rank finds the same first rank that differs from rank 0 */
    int r = -1, others = 0;
    for (int i = 1; i < g_size; i++)
        if (memcmp(&all[i], &all[0], sizeof *all)) {
            if (r < 0)
                r = i;
            else
                others++;
        }
    if (r < 0) {
        free(all);
        return NRF_OK;
    }
    /* rank r's list to rank 0, which names the first item that differs */
    int nr = all[r].n < 0 ? 0 : all[r].n > AGREE_MAX_ITEMS ? AGREE_MAX_ITEMS : (int)all[r].n;
    free(all);
    char msg[512] = "";
    if (g_rank == r || g_rank == 0) {
        nrf_dist_item *b = g_rank == 0 ? malloc(sizeof *b * (size_t)(nr ? nr : 1)) : NULL;
        if (g_rank == 0 && !b) return nrf_fail(NRF_ERR_NOMEM, "out of memory");
        int sn = l->n < nr ? l->n : nr; /* rank r sends what rank 0 waits for */
        if (g_rank == r)
            post(0,
                 isend(l->v, (int)(sizeof *l->v * (size_t)sn), MPI_BYTE, 0, TAG_AGREE_LIST,
                       MPI_COMM_WORLD, &g_req[0]),
                 0, what);
        else
            post(0,
                 MPI_Irecv(b, (int)(sizeof *b * (size_t)nr), MPI_BYTE, r, TAG_AGREE_LIST,
                           MPI_COMM_WORLD, &g_req[0]),
                 r, what);
        st = wait_all(1, what);
        if (st == NRF_OK && g_rank == 0) {
            for (int i = 0; i < nr; i++) {
                b[i].what[sizeof b[i].what - 1] = 0;
                b[i].shown[sizeof b[i].shown - 1] = 0;
            }
            describe(msg, sizeof msg, l, b, nr, r, nrf_dist_host(0), nrf_dist_host(r), others);
            fprintf(stderr, "nerfc %s: %s\n", cmd, msg);
            fflush(stderr);
        }
        free(b);
        if (st != NRF_OK) return st;
    }
    /* the others learn it once it is said */
    NRF_TRY(nrf_dist_bcast(msg, sizeof msg, 0));
    msg[sizeof msg - 1] = 0;
    return fail_shared(NRF_ERR_ARG, msg, 1);
}

#endif
