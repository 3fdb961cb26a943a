/* GEMM driver: blocking, packing, threading and run-time dispatch. The micro-kernels live in
 * gemm_avx512.c and gemm_avx2.c (one register-blocked tile each, see gemm_kernels.h); the
 * portable C kernel below is the fallback.
 *
 * Design (BLIS-like, shaped for the MLP: K and N of a few hundred, M = batch up to 64k):
 *  - op(B) is packed into panels of kc x NR (NR = 64 floats for AVX-512); op(A) is read in
 *    place by the fp32 kernels (broadcasts from its rows or, for A^T, from its contiguous
 *    k-rows), so the big activation matrices are never copied.
 *  - K is cut into blocks of at most kc_max, balanced, fixed by K alone: the summation order of
 *    every C element (fma chain inside a block, blocks added into C in ascending order)
 *    depends on the shape only, never on the thread count or on the tiling.
 *  - Small B (forward and dX: K x N fits in L2): B is packed once per call and shared; each
 *    thread takes blocks of mc rows of C from its own contiguous range (then helps the
 *    others), looping over all of K per block, so a C block stays in L2 while the K blocks
 *    are added in, and a layer's output rows stay on the core that reads them next.
 *  - Large B (dW: the reduction runs over the batch): each thread owns a fixed slab of C
 *    (columns, or rows if C is narrow) and runs the classic jc / pc / ic loops over it with
 *    its own packed B panels, prefetching the next K block while it computes this one; no
 *    barriers, no cross-thread reduction.
 *  - Narrow C (N <= 4: the density and colour heads): dot products along K (op(A) = A) or
 *    vectors along M (op(A) = A^T), instead of a 64-wide tile that would be mostly padding. */
#include "field/gemm.h"

#include "core/cpu.h"
#include "core/mem.h"
#include "field/gemm_kernels.h"

#include <omp.h>
#include <string.h>

/* ---------------------------------------------------------------- reference ---------- */

void nrf_sgemm_ref(int transA, int transB, int M, int N, int K, float alpha, const float *A,
                   int lda, const float *B, int ldb, float beta, float *C, int ldc) {
    for (int i = 0; i < M; i++)
        for (int j = 0; j < N; j++) {
            float s = 0.0f;
            for (int k = 0; k < K; k++) {
                float a = transA ? A[(size_t)k * lda + i] : A[(size_t)i * lda + k];
                float b = transB ? B[(size_t)j * ldb + k] : B[(size_t)k * ldb + j];
                s += a * b;
            }
            float *c = &C[(size_t)i * ldc + j];
            *c = beta == 0.0f ? alpha * s : alpha * s + beta * *c;
        }
}

/* ---------------------------------------------------------------- packing ------------ */

void nrf_gemm_pack_generic(int transB, const float *B, ptrdiff_t ldb, int k0, int kc, int n0,
                           int nc, int nr, float *out) {
    int np = (nc + nr - 1) / nr;
    for (int p = 0; p < np; p++) {
        float *o = out + (size_t)p * kc * nr;
        int j0 = n0 + p * nr, w = nc - p * nr < nr ? nc - p * nr : nr;
        if (!transB) {
            for (int k = 0; k < kc; k++) {
                memcpy(o + (size_t)k * nr, B + (size_t)(k0 + k) * ldb + j0, (size_t)w * 4);
                if (w < nr) memset(o + (size_t)k * nr + w, 0, (size_t)(nr - w) * 4);
            }
        } else {
            for (int j = 0; j < w; j++) {
                const float *s = B + (size_t)(j0 + j) * ldb + k0;
                for (int k = 0; k < kc; k++) o[(size_t)k * nr + j] = s[k];
            }
            if (w < nr)
                for (int k = 0; k < kc; k++)
                    memset(o + (size_t)k * nr + w, 0, (size_t)(nr - w) * 4);
        }
    }
}

/* ---------------------------------------------------------------- portable kernel ---- */

enum { SC_MR = 4, SC_NR = 16 };

static inline void kern_scalar(int kc, const float *a, ptrdiff_t rs, ptrdiff_t cs, const float *bp,
                               float *c, ptrdiff_t ldc, int mr, int nr, float alpha, float beta) {
    float acc[SC_MR][SC_NR];
    const float *ar[SC_MR];
    memset(acc, 0, sizeof acc);
    for (int i = 0; i < SC_MR; i++) ar[i] = a + (i < mr ? i : mr - 1) * rs;
    for (int k = 0; k < kc; k++) {
        const float *b = bp + (size_t)k * SC_NR;
        for (int i = 0; i < SC_MR; i++) {
            float av = ar[i][k * cs];
            for (int j = 0; j < SC_NR; j++) acc[i][j] += av * b[j];
        }
    }
    for (int i = 0; i < mr; i++) {
        float *cr = c + i * ldc;
        for (int j = 0; j < nr; j++)
            cr[j] = beta == 0.0f ? acc[i][j] * alpha : acc[i][j] * alpha + cr[j] * beta;
    }
}

static void kern_scalar_n(int kc, const float *a, ptrdiff_t lda, const float *bp, float *c,
                          ptrdiff_t ldc, int mr, int nr, float alpha, float beta) {
    kern_scalar(kc, a, lda, 1, bp, c, ldc, mr, nr, alpha, beta);
}

static void kern_scalar_t(int kc, const float *a, ptrdiff_t lda, const float *bp, float *c,
                          ptrdiff_t ldc, int mr, int nr, float alpha, float beta) {
    kern_scalar(kc, a, 1, lda, bp, c, ldc, mr, nr, alpha, beta);
}

static const nrf_gemm_arch arch_scalar = {
    .mr = SC_MR,
    .nr = SC_NR,
    .kc_max = 256,
    .mc = 64,
    .nc = 256,
    .kern_n = kern_scalar_n,
    .kern_t = kern_scalar_t,
    .pack = nrf_gemm_pack_generic,
};

/* ---------------------------------------------------------------- buffers ------------ */

/* Slot 0: packed B (shared by the team on the small-B path: the calling thread's), slot 1: the
 * calling thread's partial sums (large-B chunk mode). */
enum { TL_B = 0, TL_P = 1, TL_SLOTS = 2 };
static _Thread_local nrf_scratch tl_buf[TL_SLOTS];

/* The calling thread's scratch slot, at least n floats (contents undefined); NULL on OOM. */
static float *tl_get(int slot, size_t n) {
    return nrf_scratch_reserve(&tl_buf[slot], n);
}

void nrf_sgemm_release_buffers(void) {
    for (int i = 0; i < TL_SLOTS; i++) nrf_scratch_release(&tl_buf[i]);
}

/* ---------------------------------------------------------------- driver ------------- */

/* Shared B is packed once when it is at most this many floats (fits L2 beside the C block). */
#define SMALL_B_MAX_FLOATS (160 * 1024)
/* Large-B chunk mode: K chunks of about CHUNK_K, at most CHUNK_MAX of them and
 * CHUNK_MAX_FLOATS of partial sums, for C of at most CHUNK_C_MAX_FLOATS. */
#define CHUNK_K 2048
#define CHUNK_MAX 16
#define CHUNK_MAX_FLOATS (4u << 20)
#define CHUNK_C_MAX_FLOATS (512u << 10)
/* Team size cap (the per-thread schedule slots). */
#define NRF_GEMM_MAX_THREADS 64

typedef struct {
    const nrf_gemm_arch *ar;
    nrf_gemm_kern_fn kern;
    int ta, tb, M, N, K;
    float alpha, beta;
    const float *A, *B;
    ptrdiff_t lda, ldb, ldc;
    float *C;
    int nkb, kcb; /* K block b covers [b * kcb, min(K, (b + 1) * kcb)) */
    /* small-B path */
    float *bp;
    int npan, mc, nmb;
    struct {
        _Alignas(64) int next;
    } sched[NRF_GEMM_MAX_THREADS]; /* per-thread claim counters, see next_block */
    int split_n, units;
    /* large-B chunk mode */
    float *part;
    int bpc, failed;
} gemm_ctx;

static inline const float *a_at(const gemm_ctx *g, int i, int k) {
    return g->ta ? g->A + (size_t)k * g->lda + i : g->A + (size_t)i * g->lda + k;
}

/* Plain loops over a C region, used only if a packing buffer cannot be allocated. */
static void region_plain(const gemm_ctx *g, int m0, int m1, int n0, int n1) {
    for (int i = m0; i < m1; i++)
        for (int j = n0; j < n1; j++) {
            float s = 0.0f;
            for (int k = 0; k < g->K; k++) {
                float b = g->tb ? g->B[(size_t)j * g->ldb + k] : g->B[(size_t)k * g->ldb + j];
                s += *a_at(g, i, k) * b;
            }
            float *c = &g->C[(size_t)i * g->ldc + j];
            *c = g->beta == 0.0f ? g->alpha * s : g->alpha * s + g->beta * *c;
        }
}

/* Software prefetch of the next block's operands, spread over the current block's tiles so
 * the DRAM reads overlap the arithmetic (the hardware prefetchers only start once a stream is
 * being read, which would leave the packing and the first tiles of every block waiting). */
typedef struct {
    const char *base;
    size_t stride; /* bytes between rows */
    size_t width;  /* bytes per row */
    int rows, r;
    const char *p, *end; /* current row's remaining lines */
} pf_stream;

static void pf_init(pf_stream *s, const float *base, ptrdiff_t ld, int rows, int width) {
    s->base = (const char *)base;
    s->stride = (size_t)ld * sizeof(float);
    s->width = (size_t)width * sizeof(float);
    s->rows = width > 0 ? rows : 0;
    s->r = 0;
    s->p = s->end = NULL;
}

static size_t pf_lines(const pf_stream *s) {
    if (s->rows <= 0) return 0;
    return (size_t)s->rows * ((s->width + 63) / 64 + 1);
}

static void pf_step(pf_stream *s, int n) {
    while (n > 0) {
        if (s->p >= s->end) {
            if (s->r >= s->rows) return;
            const char *row = s->base + (size_t)s->r++ * s->stride;
            s->p = (const char *)((uintptr_t)row & ~(uintptr_t)63);
            s->end = row + s->width;
        }
        __builtin_prefetch(s->p, 0, 2); /* into L2 */
        s->p += 64;
        n--;
    }
}

/* Prefetch streams for op(A) rows i0..i0+mc, k range k0..k0+kc. */
static void pf_a(pf_stream *s, const gemm_ctx *g, int i0, int mc, int k0, int kc) {
    if (g->ta)
        pf_init(s, g->A + (size_t)k0 * g->lda + i0, g->lda, kc, mc);
    else
        pf_init(s, g->A + (size_t)i0 * g->lda + k0, g->lda, mc, kc);
}

/* ... and op(B), k range k0..k0+kc, columns j0..j0+nc. */
static void pf_b(pf_stream *s, const gemm_ctx *g, int k0, int kc, int j0, int nc) {
    if (g->tb)
        pf_init(s, g->B + (size_t)j0 * g->ldb + k0, g->ldb, nc, kc);
    else
        pf_init(s, g->B + (size_t)k0 * g->ldb + j0, g->ldb, kc, nc);
}

static inline int kblock(const gemm_ctx *g, int b, int *kc) {
    int k0 = b * g->kcb;
    *kc = g->K - k0 < g->kcb ? g->K - k0 : g->kcb;
    return k0;
}

/* Row blocks: thread t owns the contiguous range [t * nmb / nth, (t + 1) * nmb / nth), so
 * consecutive calls touch the same rows from the same core (the layer's output is the next
 * layer's input); a thread that runs out claims blocks from the others' ranges, so a core
 * slowed by other work does not hold up the call. Claims are fetch-adds on the owner's
 * counter; which thread computes a block does not change its result. */
static int block_lo(const gemm_ctx *g, int t, int nth) {
    return (int)((long long)g->nmb * t / nth);
}

static int next_block(gemm_ctx *g, int tid, int nth, int *victim) {
    if (nth == 1) return g->sched[0].next++;
    for (; *victim < nth; ++*victim) {
        int v = (tid + *victim) % nth;
        int b = __atomic_fetch_add(&g->sched[v].next, 1, __ATOMIC_RELAXED);
        if (b < block_lo(g, v + 1, nth)) return b;
    }
    return g->nmb;
}

static void small_b_body(gemm_ctx *g, int tid, int nth) {
    const nrf_gemm_arch *ar = g->ar;
    const int NR = ar->nr, MR = ar->mr;
    int ntask = g->nkb * g->npan;
    for (int t = tid; t < ntask; t += nth) {
        int b = t / g->npan, p = t % g->npan, kc;
        int k0 = kblock(g, b, &kc);
        int j0 = p * NR, nc = g->N - j0 < NR ? g->N - j0 : NR;
        ar->pack(g->tb, g->B, g->ldb, k0, kc, j0, nc, NR,
                 g->bp + (size_t)k0 * g->npan * NR + (size_t)p * kc * NR);
    }
    g->sched[tid].next = block_lo(g, tid, nth);
    if (nth > 1) {
#pragma omp barrier
    }
    int victim = 0;
    int mb = next_block(g, tid, nth, &victim);
    while (mb < g->nmb) {
        int i0 = mb * g->mc, mc = g->M - i0 < g->mc ? g->M - i0 : g->mc;
        for (int b = 0; b < g->nkb; b++) {
            int kc, k0 = kblock(g, b, &kc);
            float be = b == 0 ? g->beta : 1.0f;
            const float *bpb = g->bp + (size_t)k0 * g->npan * NR;
            for (int p = 0; p < g->npan; p++) {
                int j0 = p * NR, nr = g->N - j0 < NR ? g->N - j0 : NR;
                const float *bpp = bpb + (size_t)p * kc * NR;
                for (int ir = 0; ir < mc; ir += MR) {
                    int i = i0 + ir;
                    g->kern(kc, a_at(g, i, k0), g->lda, bpp, g->C + (size_t)i * g->ldc + j0, g->ldc,
                            mc - ir < MR ? mc - ir : MR, nr, g->alpha, be);
                }
            }
        }
        mb = next_block(g, tid, nth, &victim);
    }
}

/* C region rows m0..m1, columns n0..n1, over K blocks kb0..kb1, written to out (row i of the
 * region at out + (i - m0) * ldo, columns from n0) as alpha * sum + beta * out.
 * Returns 0 if a packing buffer cannot be had (nothing done). */
static int large_b_region(gemm_ctx *g, int m0, int m1, int n0, int n1, int kb0, int kb1, float *out,
                          ptrdiff_t ldo, float alpha, float beta) {
    const nrf_gemm_arch *ar = g->ar;
    const int NR = ar->nr, MR = ar->mr;
    int ncmax = n1 - n0 < ar->nc ? n1 - n0 : ar->nc;
    float *bp = tl_get(TL_B, (size_t)g->kcb * ((ncmax + NR - 1) / NR) * NR);
    if (!bp) return 0;
    for (int jc = n0; jc < n1; jc += ar->nc) {
        int nc = n1 - jc < ar->nc ? n1 - jc : ar->nc;
        int npan = (nc + NR - 1) / NR;
        for (int b = kb0; b < kb1; b++) {
            int kc, k0 = kblock(g, b, &kc);
            float be = b == kb0 ? beta : 1.0f;
            ar->pack(g->tb, g->B, g->ldb, k0, kc, jc, nc, NR, bp);
            /* next block's operands: the following K block, or the first of the next jc */
            pf_stream pa = {0}, pb = {0};
            size_t lines = 0;
            {
                int bn = b + 1, jn = jc, ncn = nc;
                if (bn == kb1) {
                    bn = kb0;
                    jn = jc + ar->nc;
                    ncn = n1 - jn < ar->nc ? n1 - jn : ar->nc;
                }
                if (jn < n1) {
                    int kcn, k0n = kblock(g, bn, &kcn);
                    pf_b(&pb, g, k0n, kcn, jn, ncn);
                    pf_a(&pa, g, m0, m1 - m0, k0n, kcn);
                    lines = pf_lines(&pa) + pf_lines(&pb);
                }
            }
            int tiles = npan * ((m1 - m0 + MR - 1) / MR);
            int per = (int)(lines / (size_t)tiles) + 1;
            for (int ic = m0; ic < m1; ic += ar->mc) {
                int mc = m1 - ic < ar->mc ? m1 - ic : ar->mc;
                for (int p = 0; p < npan; p++) {
                    int j0 = jc + p * NR, nr = jc + nc - j0 < NR ? jc + nc - j0 : NR;
                    const float *bpp = bp + (size_t)p * kc * NR;
                    for (int ir = 0; ir < mc; ir += MR) {
                        int i = ic + ir;
                        g->kern(kc, a_at(g, i, k0), g->lda, bpp,
                                out + (size_t)(i - m0) * ldo + (j0 - n0), ldo,
                                mc - ir < MR ? mc - ir : MR, nr, alpha, be);
                        if (lines) {
                            pf_step(&pb, per);
                            pf_step(&pa, per);
                        }
                    }
                }
            }
        }
    }
    return 1;
}

/* Slab mode: thread tid owns a fixed slab of C and runs all of K over it. */
static void large_b_slab(gemm_ctx *g, int tid, int nth) {
    int u0 = (int)((long long)g->units * tid / nth),
        u1 = (int)((long long)g->units * (tid + 1) / nth);
    int m0 = 0, m1 = g->M, n0 = 0, n1 = g->N;
    if (g->split_n) {
        n0 = u0 * 16;
        n1 = u1 * 16 < g->N ? u1 * 16 : g->N;
    } else {
        m0 = u0 * g->ar->mr;
        m1 = u1 * g->ar->mr < g->M ? u1 * g->ar->mr : g->M;
    }
    if (m0 >= m1 || n0 >= n1) return;
    if (!large_b_region(g, m0, m1, n0, n1, 0, g->nkb, g->C + (size_t)m0 * g->ldc + n0, g->ldc,
                        g->alpha, g->beta))
        region_plain(g, m0, m1, n0, n1);
}

/* Chunk mode (small C, long K: dW): K is cut into nmb fixed chunks of bpc K blocks; chunk c's
 * product goes to its own partial P_c (M x N), the chunks are shared out like the row blocks
 * of the small-B path, and C = alpha * (P_0 + P_1 + ...) + beta * C is summed in chunk order.
 * Every thread works on all of C and reads only its chunks' rows of A and B. */
static void large_b_chunks(gemm_ctx *g, int tid, int nth) {
    size_t psz = (size_t)g->M * g->N;
    g->sched[tid].next = block_lo(g, tid, nth);
    if (nth > 1) {
#pragma omp barrier
    }
    int victim = 0;
    for (int c = next_block(g, tid, nth, &victim); c < g->nmb;
         c = next_block(g, tid, nth, &victim)) {
        int kb0 = c * g->bpc, kb1 = kb0 + g->bpc < g->nkb ? kb0 + g->bpc : g->nkb;
        if (!large_b_region(g, 0, g->M, 0, g->N, kb0, kb1, g->part + psz * c, g->N, 1.0f, 0.0f))
            __atomic_store_n(&g->failed, 1, __ATOMIC_RELAXED);
    }
    if (nth > 1) {
#pragma omp barrier
    }
    if (__atomic_load_n(&g->failed, __ATOMIC_RELAXED)) {
        if (tid == 0) region_plain(g, 0, g->M, 0, g->N);
        return;
    }
    int i0 = (int)((long long)g->M * tid / nth), i1 = (int)((long long)g->M * (tid + 1) / nth);
    for (int i = i0; i < i1; i++) {
        float *cr = g->C + (size_t)i * g->ldc;
        const float *p0 = g->part + (size_t)i * g->N;
        for (int j = 0; j < g->N; j++) {
            float s = p0[j];
            for (int c = 1; c < g->nmb; c++) s += p0[psz * c + j];
            cr[j] = g->beta == 0.0f ? s * g->alpha : s * g->alpha + cr[j] * g->beta;
        }
    }
}

/* Narrow C (N <= NRF_GEMM_NARROW_N): dot products (op(A) = A) or A^T-vectorised chains. */
#define NARROW_DOT_MAX_K 8192

typedef struct {
    const nrf_gemm_arch *ar;
    int ta, tb, M, N, K;
    float alpha, beta;
    const float *A, *B, *bt;
    ptrdiff_t lda, ldb, ldc, ldbt;
    float *C;
    int unit;
} narrow_ctx;

static void narrow_body(const narrow_ctx *g, int tid, int nth) {
    int units = (g->M + g->unit - 1) / g->unit;
    int i0 = (int)((long long)units * tid / nth) * g->unit;
    int i1 = (int)((long long)units * (tid + 1) / nth) * g->unit;
    if (i1 > g->M) i1 = g->M;
    if (i0 >= i1) return;
    if (g->ta)
        g->ar->mvec(i1 - i0, g->N, g->K, g->A + i0, g->lda, g->tb, g->B, g->ldb,
                    g->C + (size_t)i0 * g->ldc, g->ldc, g->alpha, g->beta);
    else
        g->ar->dot(i1 - i0, g->N, g->K, g->A + (size_t)i0 * g->lda, g->lda, g->bt, g->ldbt,
                   g->C + (size_t)i0 * g->ldc, g->ldc, g->alpha, g->beta);
}

/* Returns 0 (nothing done) when the narrow path does not apply. */
static int narrow_run(const nrf_gemm_arch *ar, int ta, int tb, int M, int N, int K, float alpha,
                      const float *A, int lda, const float *B, int ldb, float beta, float *C,
                      int ldc, int nt) {
    if (N > NRF_GEMM_NARROW_N) return 0;
    narrow_ctx g = {.ar = ar,
                    .ta = ta != 0,
                    .tb = tb != 0,
                    .M = M,
                    .N = N,
                    .K = K,
                    .alpha = alpha,
                    .beta = beta,
                    .A = A,
                    .B = B,
                    .lda = lda,
                    .ldb = ldb,
                    .ldc = ldc,
                    .C = C};
    if (ta) {
        if (!ar->mvec || M < 16) return 0;
        g.unit = 16;
    } else {
        if (!ar->dot || K > NARROW_DOT_MAX_K) return 0;
        g.ldbt = (K + 15) & ~15;
        float *bt = tl_get(TL_B, (size_t)N * g.ldbt);
        if (!bt) return 0;
        for (int j = 0; j < N; j++) {
            float *o = bt + (size_t)j * g.ldbt;
            for (int k = 0; k < K; k++) o[k] = tb ? B[(size_t)j * ldb + k] : B[(size_t)k * ldb + j];
            for (int k = K; k < g.ldbt; k++) o[k] = 0.0f;
        }
        g.bt = bt;
        g.unit = 8;
    }
    int units = (M + g.unit - 1) / g.unit;
    if (nt > units) nt = units;
    if (nt <= 1)
        narrow_body(&g, 0, 1);
    else {
#pragma omp parallel num_threads(nt)
        narrow_body(&g, omp_get_thread_num(), omp_get_num_threads());
    }
    return 1;
}

static void scale_c(int M, int N, float beta, float *C, int ldc) {
    for (int i = 0; i < M; i++) {
        float *c = C + (size_t)i * ldc;
        if (beta == 0.0f)
            memset(c, 0, (size_t)N * sizeof(float));
        else if (beta != 1.0f)
            for (int j = 0; j < N; j++) c[j] *= beta;
    }
}

static void gemm_run(const nrf_gemm_arch *ar, int transA, int transB, int M, int N, int K,
                     float alpha, const float *A, int lda, const float *B, int ldb, float beta,
                     float *C, int ldc) {
    if (M <= 0 || N <= 0) return;
    if (K <= 0 || alpha == 0.0f) {
        scale_c(M, N, beta, C, ldc);
        return;
    }
    gemm_ctx g = {
        .ar = ar,
        .kern = transA ? ar->kern_t : ar->kern_n,
        .ta = transA != 0,
        .tb = transB != 0,
        .M = M,
        .N = N,
        .K = K,
        .alpha = alpha,
        .beta = beta,
        .A = A,
        .B = B,
        .lda = lda,
        .ldb = ldb,
        .ldc = ldc,
        .C = C,
    };
    /* K blocking: a function of K (and the kernel level) only. */
    g.nkb = (K + ar->kc_max - 1) / ar->kc_max;
    g.kcb = (K + g.nkb - 1) / g.nkb;

    int nt = omp_in_parallel() ? 1 : omp_get_max_threads();
    if (nt > NRF_GEMM_MAX_THREADS) nt = NRF_GEMM_MAX_THREADS;
    double flops = 2.0 * M * N * K;
    if (flops < 4e6) nt = 1;
    if (nt < 1) nt = 1;

    if (narrow_run(ar, transA, transB, M, N, K, alpha, A, lda, B, ldb, beta, C, ldc, nt)) return;

    int npan = (N + ar->nr - 1) / ar->nr;
    if ((size_t)K * npan * ar->nr <= SMALL_B_MAX_FLOATS) {
        g.npan = npan;
        g.bp = tl_get(TL_B, (size_t)K * npan * ar->nr);
        if (!g.bp) {
            region_plain(&g, 0, M, 0, N);
            return;
        }
        /* Row blocks: a few per thread for balance (does not affect results). */
        int mcmax = ar->mc;
        int want = (M + 4 * nt - 1) / (4 * nt);
        want = (want + ar->mr - 1) / ar->mr * ar->mr;
        g.mc = want < mcmax ? want : mcmax;
        if (g.mc < ar->mr) g.mc = ar->mr;
        g.nmb = (M + g.mc - 1) / g.mc;
        if (nt > g.nmb) nt = g.nmb;
        if (nt == 1)
            small_b_body(&g, 0, 1);
        else {
#pragma omp parallel num_threads(nt)
            small_b_body(&g, omp_get_thread_num(), omp_get_num_threads());
        }
    } else {
        /* Chunk mode for long K with a small C (a function of the shape only). */
        size_t psz = (size_t)M * N;
        g.bpc = (CHUNK_K + g.kcb - 1) / g.kcb;
        if (g.bpc < 1) g.bpc = 1;
        g.nmb = (g.nkb + g.bpc - 1) / g.bpc;
        while (g.nmb > CHUNK_MAX || (g.nmb > 1 && (size_t)g.nmb * psz > CHUNK_MAX_FLOATS)) {
            g.bpc *= 2;
            g.nmb = (g.nkb + g.bpc - 1) / g.bpc;
        }
        if (g.nmb >= 2 && psz <= CHUNK_C_MAX_FLOATS) {
            g.part = tl_get(TL_P, psz * g.nmb);
            if (!g.part) {
                region_plain(&g, 0, M, 0, N);
                return;
            }
            if (nt > g.nmb) nt = g.nmb;
            if (nt == 1)
                large_b_chunks(&g, 0, 1);
            else {
#pragma omp parallel num_threads(nt)
                large_b_chunks(&g, omp_get_thread_num(), omp_get_num_threads());
            }
            return;
        }
        int un = (N + 15) / 16, um = (M + ar->mr - 1) / ar->mr;
        g.split_n = un >= 2 * nt || un >= um;
        g.units = g.split_n ? un : um;
        if (nt > g.units) nt = g.units;
        if (nt == 1)
            large_b_slab(&g, 0, 1);
        else {
#pragma omp parallel num_threads(nt)
            large_b_slab(&g, omp_get_thread_num(), omp_get_num_threads());
        }
    }
}

static const nrf_gemm_arch *pick_arch(void) {
    nrf_simd_level l = nrf_cpu_simd();
    if (l >= NRF_SIMD_AVX512) return nrf_gemm_arch_avx512();
    if (l >= NRF_SIMD_AVX2) return nrf_gemm_arch_avx2();
    return &arch_scalar;
}

void nrf_sgemm(int transA, int transB, int M, int N, int K, float alpha, const float *A, int lda,
               const float *B, int ldb, float beta, float *C, int ldc) {
    gemm_run(pick_arch(), transA, transB, M, N, K, alpha, A, lda, B, ldb, beta, C, ldc);
}
