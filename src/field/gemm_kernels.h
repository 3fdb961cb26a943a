/* Internal to the gemm: micro-kernel descriptors shared by gemm.c and the per-ISA files.
 *
 * A micro-kernel computes one MR x NR tile of C over a block of kc reduction steps:
 *   acc[i][j] = sum_{k < kc} A(i, k) * Bp[k * NR + j]       (fma chain in ascending k)
 *   C[i][j]   = beta == 0 ? alpha * acc : fma(acc, alpha, beta * C)   for i < mr, j < nr
 * A is read in place: kern_n reads A(i, k) = a[i * lda + k] (op(A) = A), kern_t reads
 * A(i, k) = a[k * lda + i] (op(A) = A^T); rows i >= mr are never read. Bp is a packed panel:
 * kc rows of NR floats, 64-byte aligned, columns >= nr zero. Every lane of C goes through the
 * same arithmetic whatever mr/nr the call has, so the tiling never changes a result. */
#ifndef NRF_FIELD_GEMM_KERNELS_H
#define NRF_FIELD_GEMM_KERNELS_H

#include <stddef.h>
#include <stdint.h>

typedef void (*nrf_gemm_kern_fn)(int kc, const float *a, ptrdiff_t lda, const float *bp, float *c,
                                 ptrdiff_t ldc, int mr, int nr, float alpha, float beta);

/* Packs rows k0..k0+kc of op(B), columns n0..n0+nc, into ceil(nc/nr) panels of kc x nr
 * (panel p at out + p * kc * nr), zero-padding the last panel. */
typedef void (*nrf_gemm_pack_fn)(int transB, const float *B, ptrdiff_t ldb, int k0, int kc, int n0,
                                 int nc, int nr, float *out);

/* Narrow-C kernels (N <= NRF_GEMM_NARROW_N), where a 64-wide tile would be mostly padding.
 * dot: op(A) = A; C[i][j] (i < rows) from dot products of A rows with bt rows (bt = op(B)^T,
 * N rows of ldbt >= K floats, zero past K, 64-byte aligned): each lane accumulates
 * k = lane (mod 16) in ascending order, then the lanes are summed by a fixed tree.
 * mvec: op(A) = A^T stored K x M (lda), A pointing at column i0; vectorised over i, one fma
 * chain per element over each fixed block of 256 k, the blocks added in order. */
#define NRF_GEMM_NARROW_N 4
typedef void (*nrf_gemm_dot_fn)(int rows, int N, int K, const float *A, ptrdiff_t lda,
                                const float *bt, ptrdiff_t ldbt, float *C, ptrdiff_t ldc,
                                float alpha, float beta);
typedef void (*nrf_gemm_mvec_fn)(int rows, int N, int K, const float *A, ptrdiff_t lda, int transB,
                                 const float *B, ptrdiff_t ldb, float *C, ptrdiff_t ldc,
                                 float alpha, float beta);

typedef struct {
    int mr, nr; /* tile */
    int kc_max; /* reduction block (B panel kc x nr should sit in L1) */
    int mc, nc; /* cache blocks (multiples of mr / nr) */
    nrf_gemm_kern_fn kern_n, kern_t;
    nrf_gemm_pack_fn pack;
    nrf_gemm_dot_fn dot; /* optional narrow-C paths */
    nrf_gemm_mvec_fn mvec;
} nrf_gemm_arch;

const nrf_gemm_arch *nrf_gemm_arch_avx512(void);
const nrf_gemm_arch *nrf_gemm_arch_avx2(void);

/* Generic packing (portable C), usable by any arch with 4-byte elements. */
void nrf_gemm_pack_generic(int transB, const float *B, ptrdiff_t ldb, int k0, int kc, int n0,
                           int nc, int nr, float *out);

#endif
