#include "core/dist.h"

#include <stdint.h>
#include <string.h>

void nrf_dist_split(size_t n, int rank, size_t *lo, size_t *hi) {
    size_t N = (size_t)nrf_dist_size(), r = (size_t)rank;
    *lo = n / N * r + (r < n % N ? r : n % N);
    *hi = *lo + n / N + (r < n % N);
}

#ifndef NRF_HAVE_MPI

/* A job of one: nothing travels. */
nrf_status nrf_dist_init(int *argc, char ***argv) {
    (void)argc, (void)argv;
    return NRF_OK;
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

#else

#include "core/log.h"

#include <limits.h>
#include <mpi.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include <unistd.h>

enum { TAG_SUM = 1, TAG_RS, TAG_AG, TAG_G0, TAG_BCAST, TAG_USER = 64 };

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
    return g_on && rank >= 0 && rank < g_size ? g_hosts[rank] : "localhost";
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

nrf_status nrf_dist_init(int *argc, char ***argv) {
    /* started by a launcher: Open MPI's mpirun, or PMI/PMIx (srun, other MPIs) */
    if (!getenv("OMPI_COMM_WORLD_SIZE") && !getenv("PMIX_RANK") && !getenv("PMI_RANK") &&
        !getenv("PMI_SIZE"))
        return NRF_OK;
    int provided = 0;
    if (MPI_Init_thread(argc, argv, MPI_THREAD_FUNNELED, &provided) != MPI_SUCCESS)
        return nrf_fail(NRF_ERR_STATE, "MPI_Init failed");
    MPI_Comm_set_errhandler(MPI_COMM_WORLD, MPI_ERRORS_RETURN);
    MPI_Comm_rank(MPI_COMM_WORLD, &g_rank);
    MPI_Comm_size(MPI_COMM_WORLD, &g_size);
    const char *t = getenv("NRF_DIST_TIMEOUT");
    if (t && atof(t) > 0) g_timeout = atof(t);
    g_hosts = calloc((size_t)g_size, sizeof *g_hosts);
    g_req = malloc(sizeof(MPI_Request) * 2 * (size_t)g_size);
    g_peer = malloc(sizeof(int) * 2 * (size_t)g_size);
    if (!g_hosts || !g_req || !g_peer) return nrf_fail(NRF_ERR_NOMEM, "out of memory for MPI");
    int len = 0;
    MPI_Get_processor_name(g_hosts[g_rank], &len);
    int e = MPI_Allgather(MPI_IN_PLACE, 0, MPI_DATATYPE_NULL, g_hosts, MPI_MAX_PROCESSOR_NAME,
                          MPI_CHAR, MPI_COMM_WORLD);
    if (e != MPI_SUCCESS) die("exchanging host names", e);
    g_on = 1;
    if (g_rank > 0) nrf_log_mute(1); /* one voice: rank 0's */
    return NRF_OK;
}

void nrf_dist_finalize(void) {
    if (!g_on) return;
    MPI_Finalize();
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

#endif
