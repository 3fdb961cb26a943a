/* CPU feature detection for run-time kernel dispatch.
 * NRF_SIMD=scalar|avx2|avx512 in the environment caps the level (for tests and A/B timing). */
#ifndef NRF_CORE_CPU_H
#define NRF_CORE_CPU_H

typedef enum { NRF_SIMD_SCALAR = 0, NRF_SIMD_AVX2 = 1, NRF_SIMD_AVX512 = 2 } nrf_simd_level;

/* Highest level both the CPU and NRF_SIMD allow. */
nrf_simd_level nrf_cpu_simd(void);
/* Override for tests; pass -1 to restore detection. */
void nrf_cpu_force_simd(int level);
const char *nrf_simd_name(nrf_simd_level l);
const char *nrf_cpu_model(void);

#endif
