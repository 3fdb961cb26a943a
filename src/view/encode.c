#include "view/view.h"

#include "io/image.h"

#include <jpeglib.h>
#include <png.h>
#include <setjmp.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static unsigned char to_u8(float v) {
    /* the rounding of nerfc render's PNGs (io/image.c), so a lossless still matches them */
    if (!(v > 0.0f)) return 0;
    if (v >= 1.0f) return 255;
    return (unsigned char)(v * 255.0f + 0.5f);
}

void nrf_view_to_rgb8(int mode, int n, const float *rgb, const float *depth, const float *opacity,
                      float near, float far, unsigned char *out) {
    /* [n][3] float (mode 0), or depth/opacity [n] -> [n][3] uint8 */
    if (mode == 1) {
        float n0 = near > 1e-6f ? near : 1e-6f, f0 = far > n0 ? far : 2 * n0;
        float inv_n = 1.0f / n0, inv_f = 1.0f / f0;
        for (int i = 0; i < n; i++) {
            unsigned char *px = out + 3 * (size_t)i;
            float a = opacity[i];
            if (!(a > NRF_DEPTH_OPACITY_MIN)) {
                px[0] = px[1] = px[2] = 0;
                continue;
            }
            float z = depth[i] / a;
            float t = (1.0f / (z > n0 ? z : n0) - inv_f) / (inv_n - inv_f);
            nrf_turbo(t, px);
        }
    } else if (mode == 2) {
        for (int i = 0; i < n; i++)
            out[3 * i] = out[3 * i + 1] = out[3 * i + 2] = to_u8(opacity[i]);
    } else {
        for (size_t i = 0; i < (size_t)n * 3; i++) out[i] = to_u8(rgb[i]);
    }
}

typedef struct {
    struct jpeg_error_mgr pub;
    jmp_buf jb;
} jpeg_err;

static void jpeg_on_error(j_common_ptr c) {
    longjmp(((jpeg_err *)c->err)->jb, 1);
}

nrf_status nrf_view_encode_jpeg(const unsigned char *rgb, int w, int h, int quality,
                                unsigned char **out, size_t *size) {
    struct jpeg_compress_struct c;
    jpeg_err err;
    unsigned char *buf = NULL;
    unsigned long len = 0;
    c.err = jpeg_std_error(&err.pub);
    err.pub.error_exit = jpeg_on_error;
    if (setjmp(err.jb)) {
        jpeg_destroy_compress(&c);
        free(buf);
        return nrf_fail(NRF_ERR_IO, "JPEG encoding of a %dx%d frame failed", w, h);
    }
    jpeg_create_compress(&c);
    jpeg_mem_dest(&c, &buf, &len);
    c.image_width = (JDIMENSION)w;
    c.image_height = (JDIMENSION)h;
    c.input_components = 3;
    c.in_color_space = JCS_RGB;
    jpeg_set_defaults(&c);
    jpeg_set_quality(&c, quality, TRUE);
    c.dct_method = JDCT_ISLOW;
    jpeg_start_compress(&c, TRUE);
    while (c.next_scanline < c.image_height) {
        JSAMPROW row = (JSAMPROW)(rgb + (size_t)c.next_scanline * w * 3);
        jpeg_write_scanlines(&c, &row, 1);
    }
    jpeg_finish_compress(&c);
    jpeg_destroy_compress(&c);
    *out = buf;
    *size = len;
    return NRF_OK;
}

typedef struct {
    unsigned char *p;
    size_t n, cap;
    int oom;
} png_buf;

static void png_buf_write(png_structp png, png_bytep data, png_size_t len) {
    png_buf *b = png_get_io_ptr(png);
    if (b->oom) return;
    if (b->n + len > b->cap) {
        size_t cap = b->cap ? b->cap : 65536;
        while (cap < b->n + len) cap *= 2;
        unsigned char *q = realloc(b->p, cap);
        if (!q) {
            b->oom = 1;
            return;
        }
        b->p = q, b->cap = cap;
    }
    memcpy(b->p + b->n, data, len);
    b->n += len;
}

static void png_buf_flush(png_structp png) {
    (void)png;
}

nrf_status nrf_view_encode_png(const unsigned char *rgb, int w, int h, unsigned char **out,
                               size_t *size) {
    png_buf b = {0};
    png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, NULL, NULL, NULL);
    png_infop info = png ? png_create_info_struct(png) : NULL;
    if (!png || !info) {
        png_destroy_write_struct(&png, &info);
        return nrf_fail(NRF_ERR_NOMEM, "out of memory encoding a PNG");
    }
    if (setjmp(png_jmpbuf(png))) {
        png_destroy_write_struct(&png, &info);
        free(b.p);
        return nrf_fail(NRF_ERR_IO, "PNG encoding of a %dx%d frame failed", w, h);
    }
    png_set_write_fn(png, &b, png_buf_write, png_buf_flush);
    png_set_IHDR(png, info, (png_uint_32)w, (png_uint_32)h, 8, PNG_COLOR_TYPE_RGB,
                 PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
    png_set_compression_level(png, 3);
    png_write_info(png, info);
    for (int y = 0; y < h; y++) png_write_row(png, (png_bytep)(rgb + (size_t)y * w * 3));
    png_write_end(png, info);
    png_destroy_write_struct(&png, &info);
    if (b.oom) {
        free(b.p);
        return nrf_fail(NRF_ERR_NOMEM, "out of memory encoding a PNG");
    }
    *out = b.p;
    *size = b.n;
    return NRF_OK;
}
