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
/* Width and height from the file's header only (size limits checked, no pixels decoded). */
nrf_status nrf_image_size(const char *path, int *w, int *h);
/* Writes an 8-bit PNG with img->c channels, atomically. */
nrf_status nrf_image_write_png(const char *path, const nrf_image *img);
/* Writes a 16-bit PNG (c = 1 grey, 2 grey+alpha, 3 RGB, 4 RGBA) from interleaved host-order
 * samples [w*h*c], row-major, top row first, atomically. Values are stored exactly (no gAMA). */
nrf_status nrf_image_write_png16(const char *path, const uint16_t *data, int w, int h, int c);
nrf_status nrf_image_alloc(nrf_image *img, int w, int h, int c);
void nrf_image_free(nrf_image *img);

#endif
