/* Several processes on one job (MPI): rank, size and the few collectives training, rendering and
 * evaluation need. Built without MPI (or run without mpirun/srun) there is one rank and every
 * collective is a no-op, so callers never ask which case they are in.
 *
 * Every collective here is deterministic: sums run in rank order 0, 1, ..., N-1 on the rank
 * that owns a segment, so every rank ends with bit-identical results. Each waits for its
 * messages with a deadline (NRF_DIST_TIMEOUT seconds, default 20; time this process itself
 * spent stopped is left out): a rank that does not answer ends the job with one line naming it
 * and its host. */
#ifndef NRF_CORE_DIST_H
#define NRF_CORE_DIST_H

#include "core/status.h"

#include <stddef.h>

/* Joins the job when the process was started by an MPI launcher (mpirun, srun with PMIx);
 * otherwise, and in a build without MPI, a job of one. Call once, first thing in main. */
nrf_status nrf_dist_init(int *argc, char ***argv);
/* Leaves the job after success (every rank must call it); after a failure the process just
 * exits and the launcher ends the others. */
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

/* What this rank's collectives cost so far: seconds spent waiting for messages, bytes sent. */
void nrf_dist_traffic(double *wait_seconds, double *bytes_sent);

#endif
