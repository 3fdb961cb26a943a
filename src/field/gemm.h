/* Single-precision matrix multiply for the MLP's dense layers.
 *
 * Row-major everywhere. C is M x N:
 *   C[m][n] = alpha * sum_k op(A)[m][k] * op(B)[k][n] + beta * C[m][n]
 * op(A) = A (transA == 0: A is M x K, lda >= K) or A^T (transA != 0: A stored K x M, lda >= M);
 * likewise op(B) = B (B is K x N, ldb >= N) or B^T (B stored N x K, ldb >= K). ldc >= N.
 * beta == 0 means C is overwritten and never read (it may hold NaN).
 *
 * The three uses in the MLP (X = activations N x K, W = weights K x M, Y = N x M):
 *   forward  Y = X.W        nrf_sgemm(0, 0, N, M, K, 1, X, K, W, M, 0, Y, M)
 *   backward dX = dY.W^T    nrf_sgemm(0, 1, N, K, M, 1, dY, M, W, M, 0, dX, K)
 *   backward dW += X^T.dY   nrf_sgemm(1, 0, K, M, N, 1, X, K, dY, M, 1, dW, M)
 *
 * Called from serial code it runs on omp_get_max_threads() threads; called inside an OpenMP
 * parallel region it runs on the calling thread only. Results are bit-identical for any
 * thread count: every C element is summed in an order that depends only on the shape (the
 * reduction dimension is cut into fixed blocks, added into C in ascending order). The kernel
 * is picked at run time from nrf_cpu_simd() (AVX-512, AVX2 or portable C); results of the
 * levels agree to float rounding, not bit for bit.
 *
 * Packing buffers are per thread, kept and grown on demand, so steady-state calls allocate
 * nothing. Any M, N, K >= 1 is valid; M, N or K <= 0 only scales C by beta. */
#ifndef NRF_FIELD_GEMM_H
#define NRF_FIELD_GEMM_H

void nrf_sgemm(int transA, int transB, int M, int N, int K, float alpha, const float *A, int lda,
               const float *B, int ldb, float beta, float *C, int ldc);

/* Scalar reference: plain loops, float accumulation in ascending k, then
 * C = alpha * sum + beta * C (C not read when beta == 0). Slow; for tests. */
void nrf_sgemm_ref(int transA, int transB, int M, int N, int K, float alpha, const float *A,
                   int lda, const float *B, int ldb, float beta, float *C, int ldc);

/* Frees the calling thread's packing buffers (optional; they are otherwise kept for reuse). */
void nrf_sgemm_release_buffers(void);

#endif
