/* Several processes on one job (MPI): rank, size and the few collectives training, rendering and
 * evaluation need. Built without MPI (or run without mpirun/srun) there is one rank and every
 * collective is a no-op, so callers never ask which case they are in.
 *
 * Every collective here is deterministic: sums run in rank order 0, 1, ..., N-1 on the rank
 * that owns a segment, so every rank ends with bit-identical results. Each waits for its
 * messages with a deadline (NRF_DIST_TIMEOUT seconds, default 20; time this process itself
 * spent stopped is left out): a rank that does not answer ends the job with one line naming it
 * and its host. Joining the job (MPI_Init, the exchange of host names) and leaving it (a fence,
 * MPI_Finalize) have the same deadline. */
#ifndef NRF_CORE_DIST_H
#define NRF_CORE_DIST_H

#include "core/digest.h"
#include "core/status.h"

#include <stddef.h>
#include <stdint.h>

/* Joins the job when the process was started by an MPI launcher (mpirun, srun with PMIx);
 * otherwise a job of one. Call once, first thing in main. A build without MPI refuses a
 * launcher's job of several processes (OMPI_COMM_WORLD_SIZE, PMI_SIZE or MPI_LOCALNRANKS above
 * 1, or OMPI_COMM_WORLD_RANK, PMI_RANK or PMIX_RANK above 0): each would run the whole command
 * alone into the same outputs. The message is for the launcher's rank 0 to print
 * (nrf_dist_quiet() on the others). */
nrf_status nrf_dist_init(int *argc, char ***argv);
/* Leaves the job (every rank must call it): a fence under the deadline, then MPI_Finalize.
 * After a failure the process just exits and the launcher ends the others. */
void nrf_dist_finalize(void);
int nrf_dist_rank(void);
int nrf_dist_size(void);
int nrf_dist_compiled(void); /* 1: built with MPI */
const char *nrf_dist_host(int rank);

/* [lo, hi) of n items that rank owns: contiguous, in rank order, sizes differing by at most 1. */
void nrf_dist_split(size_t n, int rank, size_t *lo, size_t *hi);

/* v[n] summed over ranks, in rank order; the same result on every rank. */
nrf_status nrf_dist_sum(double *v, int n);
/* Every rank waits for every other. */
nrf_status nrf_dist_barrier(void);
/* Rank root's bytes to every rank. */
nrf_status nrf_dist_bcast(void *buf, size_t bytes, int root);

/* buf[n] on every rank; afterwards this rank's segment (nrf_dist_split) holds
 * sum_r w[r] * buf_r over the ranks in order (the rest of buf is left as it was). */
nrf_status nrf_dist_reduce_scatter(float *buf, size_t n, const double *w);
/* Every rank's segment of buf[n] to every rank. */
nrf_status nrf_dist_allgather(float *buf, size_t n);
nrf_status nrf_dist_allgather_i32(int *buf, size_t n);
/* Every rank's segment of buf[n] to rank 0 (the other ranks' buf is left as it was). */
nrf_status nrf_dist_gather0(float *buf, size_t n);
/* Point to point: bytes from this rank to rank dst, and from rank src into buf (tag >= 0 keeps
 * streams apart; both sides give the same one). */
nrf_status nrf_dist_send(const void *buf, size_t bytes, int dst, int tag);
nrf_status nrf_dist_recv(void *buf, size_t bytes, int src, int tag);

/* What the ranks of a job must hold alike before they compute together (the configuration, the
 * parameters, the dataset): a list of named items, each kept as a digest and a short text shown
 * when it differs. */
typedef struct {
    char what[96];  /* "view 3 (r_3.png): its pose" */
    char shown[64]; /* the value, shortened ("32x32", "0.01"), or "" */
    uint8_t digest[NRF_DIGEST_BYTES];
} nrf_dist_item;

typedef struct {
    nrf_dist_item *v;
    int n, cap;
    int oom; /* an add failed: nrf_dist_agree fails */
} nrf_dist_items;

void nrf_dist_items_init(nrf_dist_items *l);
void nrf_dist_items_free(nrf_dist_items *l);
/* Appends the item `what` (printf-style): the digest of bytes[n], shown as `shown` (NULL:
 * nothing shown). */
void nrf_dist_items_add(nrf_dist_items *l, const void *bytes, size_t n, const char *shown,
                        const char *what, ...) __attribute__((format(printf, 5, 6)));

/* Every rank compares its list with rank 0's (one exchange of a 32-byte digest of the whole
 * list; the lists themselves travel only when they differ). NRF_OK when all agree. Otherwise
 * rank 0 prints one line on stderr, "nerfc CMD: ranks 0 (HOST) and R (HOST) differ in WHAT
 * (SHOWN on rank 0, SHOWN on rank R)" naming the first item that differs and the first rank
 * that differs from rank 0, and every rank returns NRF_ERR_ARG with that message and
 * nrf_dist_quiet() set, so nothing else is printed. A job of one agrees at once. */
nrf_status nrf_dist_agree(const nrf_dist_items *l, const char *cmd);

/* 1 when the last failure is one that rank 0 reports for the whole job (nrf_dist_agree, or a
 * refused launcher in a build without MPI): print nothing more about it on this rank. */
int nrf_dist_quiet(void);

/* What this rank's collectives cost so far: seconds spent waiting for messages, bytes sent. */
void nrf_dist_traffic(double *wait_seconds, double *bytes_sent);

#endif
