/* Image read/write. Images are kept as interleaved uint8 (row-major, top row first). */
#ifndef NRF_IO_IMAGE_H
#define NRF_IO_IMAGE_H

#include "core/limits.h"
#include "core/status.h"

#include <stdint.h>

/* Default largest side and pixel count (core/limits.h: NERFC_MAX_IMAGE_SIDE and
 * NERFC_MAX_IMAGE_PIXELS change them), checked before any pixel memory is allocated. */
#define NRF_IMAGE_MAX_SIDE NRF_DEFAULT_MAX_IMAGE_SIDE
#define NRF_IMAGE_MAX_PIXELS ((unsigned long long)NRF_DEFAULT_MAX_IMAGE_PIXELS)

typedef struct {
    int w, h, c; /* c = channels: 1 grey, 2 grey+alpha, 3 RGB, 4 RGBA */
    uint8_t *data;
} nrf_image;

/* Reads a PNG (8- or 16-bit; grey, grey+alpha, RGB, RGBA, palette) or JPEG, chosen by content.
 * 16-bit samples are rounded to 8 bits. want_c = 0 keeps the file's channels (palette -> RGB(A));
 * want_c = 3 or 4 converts (grey is replicated, missing alpha is 255). */
nrf_status nrf_image_read(nrf_image *out, const char *path, int want_c);
/* Reads a single-channel greyscale PNG keeping 16-bit samples exactly (8-bit and lower depths
 * are widened to 16 bits by libpng's expansion: v * 257) into *data [w*h] (host order; caller
 * frees with free()). Anything else is an error naming the file. */
nrf_status nrf_image_read_u16(const char *path, uint16_t **data, int *w, int *h);
/* Width and height from the file's header only (size limits checked, no pixels decoded). */
nrf_status nrf_image_size(const char *path, int *w, int *h);
/* Writes an 8-bit PNG with img->c channels, atomically. */
nrf_status nrf_image_write_png(const char *path, const nrf_image *img);
/* Writes a 16-bit PNG (c = 1 grey, 2 grey+alpha, 3 RGB, 4 RGBA) from interleaved host-order
 * samples [w*h*c], row-major, top row first, atomically. Values are stored exactly (no gAMA). */
nrf_status nrf_image_write_png16(const char *path, const uint16_t *data, int w, int h, int c);
nrf_status nrf_image_alloc(nrf_image *img, int w, int h, int c);
void nrf_image_free(nrf_image *img);

/* Writers of rendered float buffers (nerfc render and eval). */
/* float RGB [w*h*3] in [0,1] -> 8-bit RGB PNG (atomic). */
nrf_status nrf_write_rgb_png(const char *path, const float *rgb, int w, int h);
/* Depth [w*h] -> 8-bit grey PNG, near..far mapped to 255..0 (near is bright), masked by
 * opacity (transparent pixels black). */
nrf_status nrf_write_depth_png(const char *path, const float *depth, const float *opacity, int w,
                               int h, float near, float far);

/* Depth outputs of `nerfc render --depth`. The depth of a pixel is the expected ray distance
 * of its visible part, depth / opacity (metric, docs/conventions.md); pixels with opacity <= 0.5
 * have none. */
#define NRF_DEPTH_OPACITY_MIN 0.5f
/* World units per 16-bit step so that 0..far fits: far / 65535. */
float nrf_depth16_scale(float far);
/* 16-bit grey PNG: value = round(depth / scale) clamped to 1..65535; 0 = no depth (atomic). */
nrf_status nrf_write_depth16_png(const char *path, const float *depth, const float *opacity, int w,
                                 int h, float scale);
/* The sidecar for the 16-bit depth PNGs: {"scale_m_per_unit": scale, "near": near, "far": far,
 * "invalid": 0, "depth": "ray_distance", "opacity_min": 0.5} (atomic). */
nrf_status nrf_write_depth_scale_json(const char *path, float scale, float near, float far);
/* 8-bit RGB preview: the turbo colormap of inverse depth, near (warm) .. far (cool), no-depth
 * pixels black (atomic). */
nrf_status nrf_write_depth_preview_png(const char *path, const float *depth, const float *opacity,
                                       int w, int h, float near, float far);
/* Opacity [w*h] in [0,1] -> 8-bit grey PNG (atomic). */
nrf_status nrf_write_opacity_png(const char *path, const float *opacity, int w, int h);
/* Google's turbo colormap (polynomial fit), v clamped to [0,1] -> 8-bit RGB. */
void nrf_turbo(float v, uint8_t rgb[3]);

#endif
