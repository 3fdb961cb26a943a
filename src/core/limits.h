/* Limits on what an input file may ask for, checked before anything is allocated. Each has a
 * default that suits every real capture, and an environment variable to change it (read once
 * by nrf_limits_from_env; values are whole numbers in [1, the hard ceiling]):
 *   NERFC_MAX_IMAGE_SIDE    pixels per image side      (default 16384, ceiling 65535)
 *   NERFC_MAX_IMAGE_PIXELS  pixels per image           (default 64 Mi, ceiling 1 Gi)
 *   NERFC_MAX_FRAMES        frames (views) per dataset (default 100000, ceiling 10 M)
 *   NERFC_MAX_POINTS        sparse points (COLMAP)     (default 50 M, ceiling 1 G) */
#ifndef NRF_CORE_LIMITS_H
#define NRF_CORE_LIMITS_H

#include "core/status.h"

#define NRF_DEFAULT_MAX_IMAGE_SIDE 16384
#define NRF_DEFAULT_MAX_IMAGE_PIXELS (64ll << 20)
#define NRF_DEFAULT_MAX_FRAMES 100000
#define NRF_DEFAULT_MAX_POINTS 50000000

typedef struct {
    long long image_side, image_pixels, frames, points;
} nrf_limits;

/* The limits in force (defaults until nrf_limits_from_env succeeds). */
extern nrf_limits nrf_limit;

/* Applies the NERFC_MAX_* variables that are set; a malformed or out-of-range value is an error
 * naming the variable, and nothing is changed. */
nrf_status nrf_limits_from_env(void);

#endif
