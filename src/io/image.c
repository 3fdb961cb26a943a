#include "io/image.h"

#include "core/fs.h"
#include "core/limits.h"
#include "core/mem.h"

#include <errno.h>
#include <jpeglib.h>
#include <math.h>
#include <jerror.h>
#include <png.h>
#include <setjmp.h>
#include <sys/stat.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static int too_big(unsigned long long w, unsigned long long h) {
    return w > (unsigned long long)nrf_limit.image_side ||
           h > (unsigned long long)nrf_limit.image_side ||
           w * h > (unsigned long long)nrf_limit.image_pixels;
}

nrf_status nrf_image_alloc(nrf_image *img, int w, int h, int c) {
    memset(img, 0, sizeof *img);
    if (w <= 0 || h <= 0 || too_big((unsigned)w, (unsigned)h) || c < 1 || c > 4)
        return nrf_fail(NRF_ERR_LIMIT, "image size %dx%dx%d outside the supported range", w, h, c);
    img->data = malloc((size_t)w * h * c);
    if (!img->data) return nrf_fail(NRF_ERR_NOMEM, "out of memory for a %dx%d image", w, h);
    img->w = w;
    img->h = h;
    img->c = c;
    return NRF_OK;
}

void nrf_image_free(nrf_image *img) {
    free(img->data);
    memset(img, 0, sizeof *img);
}

/* Converts interleaved 8-bit pixels between channel counts (1,2,3,4). */
static void convert_channels(uint8_t *dst, int dc, const uint8_t *src, int sc, size_t n) {
    for (size_t i = 0; i < n; i++) {
        const uint8_t *s = src + i * sc;
        uint8_t *d = dst + i * dc;
        uint8_t r, g, b, a;
        if (sc <= 2)
            r = g = b = s[0];
        else
            r = s[0], g = s[1], b = s[2];
        a = (sc == 2) ? s[1] : (sc == 4) ? s[3] : 255;
        if (dc == 1)
            d[0] = (uint8_t)((r * 77 + g * 150 + b * 29 + 128) >> 8);
        else if (dc == 2)
            d[0] = (uint8_t)((r * 77 + g * 150 + b * 29 + 128) >> 8), d[1] = a;
        else {
            d[0] = r, d[1] = g, d[2] = b;
            if (dc == 4) d[3] = a;
        }
    }
}

/* "exceeds the limit" message tail: the limits and how to change them. */
#define LIMIT_FMT                                                                                  \
    "exceeds the limit (%lld per side, %lld pixels; NERFC_MAX_IMAGE_SIDE, NERFC_MAX_IMAGE_PIXELS)"
#define LIMIT_ARGS nrf_limit.image_side, nrf_limit.image_pixels

static long file_size(FILE *f) {
    struct stat st;
    return fstat(fileno(f), &st) == 0 ? (long)st.st_size : -1;
}

struct png_err {
    char msg[256];
};

static void png_error_fn(png_structp p, png_const_charp msg) {
    struct png_err *e = png_get_error_ptr(p);
    snprintf(e->msg, sizeof e->msg, "%s", msg);
    png_longjmp(p, 1);
}

static void png_warn_fn(png_structp p, png_const_charp msg) {
    (void)p;
    (void)msg;
}

/* Low-level libpng: keeps the file's encoded values (no gamma conversion), scales 16-bit
 * samples to 8 with rounding, expands palettes, low bit depths and tRNS. */
static nrf_status read_png(nrf_image *out, const char *path, FILE *f, int want_c, int info_only,
                           int keep16) {
    struct png_err perr = {{0}};
    png_structp p = png_create_read_struct(PNG_LIBPNG_VER_STRING, &perr, png_error_fn, png_warn_fn);
    if (!p) return nrf_fail(NRF_ERR_NOMEM, "%s: out of memory", path);
    png_infop info = png_create_info_struct(p);
    /* Everything that changes after setjmp lives in memory behind a pointer. */
    struct {
        nrf_image tmp;
        png_bytep *rows;
        nrf_status st;
    } ctx_store = {{0}, NULL, NRF_OK}, *ctx = &ctx_store;
    if (!info) {
        png_destroy_read_struct(&p, NULL, NULL);
        return nrf_fail(NRF_ERR_NOMEM, "%s: out of memory", path);
    }
    if (setjmp(png_jmpbuf(p))) {
        free(ctx->rows);
        nrf_image_free(&ctx->tmp);
        png_destroy_read_struct(&p, &info, NULL);
        if (ctx->st != NRF_OK) return ctx->st;
        return nrf_fail(NRF_ERR_FORMAT, "%s: corrupt PNG (reading stopped at byte %ld of %ld): %s",
                        path, ftell(f), file_size(f), perr.msg);
    }
    /* Our limits are checked below (libpng's own check would call the file corrupt). */
    png_set_user_limits(p, PNG_UINT_31_MAX, PNG_UINT_31_MAX);
#ifdef FUZZING_BUILD_MODE_UNSAFE_FOR_PRODUCTION
    png_set_crc_action(p, PNG_CRC_QUIET_USE, PNG_CRC_QUIET_USE); /* reach past the checksums */
#endif
    png_init_io(p, f);
    png_read_info(p, info);
    png_uint_32 w = png_get_image_width(p, info), h = png_get_image_height(p, info);
    int ct = png_get_color_type(p, info), bd = png_get_bit_depth(p, info);
    if (too_big(w, h)) {
        png_destroy_read_struct(&p, &info, NULL);
        return nrf_fail(NRF_ERR_LIMIT, "%s: image size %ux%u " LIMIT_FMT, path, w, h, LIMIT_ARGS);
    }
    /* Deflate expands at most 1032:1, so the header's size must fit the bytes in the file. */
    struct stat st;
    unsigned long long raw = (unsigned long long)h *
                             (1 + ((unsigned long long)w * png_get_channels(p, info) * bd + 7) / 8);
    if (fstat(fileno(f), &st) == 0 && raw / 1032 > (unsigned long long)st.st_size + 4096) {
        png_destroy_read_struct(&p, &info, NULL);
        return nrf_fail(NRF_ERR_FORMAT,
                        "%s: header claims %ux%u pixels, more than the file's %lld bytes can hold",
                        path, w, h, (long long)st.st_size);
    }
    if (info_only) {
        png_destroy_read_struct(&p, &info, NULL);
        out->w = (int)w, out->h = (int)h, out->c = 0, out->data = NULL;
        return NRF_OK;
    }
    if (ct == PNG_COLOR_TYPE_PALETTE) png_set_palette_to_rgb(p);
    if (ct == PNG_COLOR_TYPE_GRAY && bd < 8) png_set_expand_gray_1_2_4_to_8(p);
    if (png_get_valid(p, info, PNG_INFO_tRNS)) png_set_tRNS_to_alpha(p);
    if (keep16 && ct != PNG_COLOR_TYPE_GRAY) {
        png_destroy_read_struct(&p, &info, NULL);
        return nrf_fail(NRF_ERR_FORMAT, "%s: a depth PNG must be single-channel greyscale", path);
    }
    if (bd == 16 && !keep16) png_set_scale_16(p);
    if (keep16 && bd < 16) png_set_expand_16(p);
    if (keep16) {
        uint16_t one = 1;
        if (*(uint8_t *)&one) png_set_swap(p); /* host order */
    }
    png_set_interlace_handling(p);
    png_read_update_info(p, info);
    int file_c = png_get_channels(p, info);
    if (file_c < 1 || file_c > 4 || png_get_bit_depth(p, info) != (keep16 ? 16 : 8))
        png_error(p, "unsupported pixel layout");
    /* 16-bit samples: two bytes each, stored as a 2-channel image of bytes */
    if (nrf_image_alloc(&ctx->tmp, (int)w, (int)h, keep16 ? 2 : file_c) != NRF_OK) {
        ctx->st = nrf_fail_prefix(NRF_ERR_NOMEM, "%s", path);
        png_error(p, "alloc");
    }
    ctx->rows = malloc(sizeof(png_bytep) * h);
    if (!ctx->rows) {
        ctx->st = nrf_fail(NRF_ERR_NOMEM, "%s: out of memory", path);
        png_error(p, "alloc");
    }
    for (png_uint_32 y = 0; y < h; y++)
        ctx->rows[y] = ctx->tmp.data + (size_t)y * w * (keep16 ? 2 : file_c);
    png_read_image(p, ctx->rows);
    png_read_end(p, NULL);
    free(ctx->rows);
    png_destroy_read_struct(&p, &info, NULL);
    nrf_image tmp = ctx->tmp;
    int c = want_c ? want_c : file_c;
    if (keep16 || c == file_c) {
        *out = tmp;
        return NRF_OK;
    }
    nrf_status s = nrf_image_alloc(out, tmp.w, tmp.h, c);
    if (s != NRF_OK) {
        nrf_image_free(&tmp);
        return nrf_fail_prefix(s, "%s", path);
    }
    convert_channels(out->data, c, tmp.data, file_c, (size_t)tmp.w * tmp.h);
    nrf_image_free(&tmp);
    return NRF_OK;
}

struct jpeg_err {
    struct jpeg_error_mgr mgr;
    jmp_buf jb;
    char msg[JMSG_LENGTH_MAX];
};

static void jpeg_error_exit(j_common_ptr cinfo) {
    struct jpeg_err *e = (struct jpeg_err *)cinfo->err;
    (*cinfo->err->format_message)(cinfo, e->msg);
    longjmp(e->jb, 1);
}

static void jpeg_silent(j_common_ptr cinfo, int level) {
    /* libjpeg only warns about a truncated file (and pads it with grey): make that an error. */
    if (level < 0 && cinfo->err->msg_code == JWRN_JPEG_EOF) (*cinfo->err->error_exit)(cinfo);
}

static nrf_status read_jpeg(nrf_image *out, const char *path, FILE *f, int want_c, int info_only) {
    struct jpeg_decompress_struct cinfo;
    struct jpeg_err jerr;
    nrf_image tmp = {0};
    memset(out, 0, sizeof *out);
    cinfo.err = jpeg_std_error(&jerr.mgr);
    jerr.mgr.error_exit = jpeg_error_exit;
    jerr.mgr.emit_message = jpeg_silent;
    if (setjmp(jerr.jb)) {
        jpeg_destroy_decompress(&cinfo);
        nrf_image_free(&tmp);
        return nrf_fail(NRF_ERR_FORMAT, "%s: corrupt JPEG (reading stopped by byte %ld of %ld): %s",
                        path, ftell(f), file_size(f), jerr.msg);
    }
    jpeg_create_decompress(&cinfo);
    jpeg_stdio_src(&cinfo, f);
    jpeg_read_header(&cinfo, TRUE);
    int gray = cinfo.jpeg_color_space == JCS_GRAYSCALE;
    cinfo.out_color_space = gray ? JCS_GRAYSCALE : JCS_RGB;
    if (too_big(cinfo.image_width, cinfo.image_height)) {
        jpeg_destroy_decompress(&cinfo);
        return nrf_fail(NRF_ERR_LIMIT, "%s: image size %ux%u " LIMIT_FMT, path, cinfo.image_width,
                        cinfo.image_height, LIMIT_ARGS);
    }
    if (info_only) {
        out->w = (int)cinfo.image_width, out->h = (int)cinfo.image_height;
        jpeg_destroy_decompress(&cinfo);
        return NRF_OK;
    }
    jpeg_start_decompress(&cinfo);
    int fc = cinfo.output_components;
    if (nrf_image_alloc(&tmp, (int)cinfo.output_width, (int)cinfo.output_height, fc) != NRF_OK) {
        jpeg_destroy_decompress(&cinfo);
        return nrf_fail_prefix(NRF_ERR_NOMEM, "%s", path);
    }
    while (cinfo.output_scanline < cinfo.output_height) {
        JSAMPROW row = tmp.data + (size_t)cinfo.output_scanline * tmp.w * fc;
        jpeg_read_scanlines(&cinfo, &row, 1);
    }
    jpeg_finish_decompress(&cinfo);
    jpeg_destroy_decompress(&cinfo);
    int c = want_c ? want_c : fc;
    if (c == fc) {
        *out = tmp;
        return NRF_OK;
    }
    nrf_status s = nrf_image_alloc(out, tmp.w, tmp.h, c);
    if (s != NRF_OK) {
        nrf_image_free(&tmp);
        return nrf_fail_prefix(s, "%s", path);
    }
    convert_channels(out->data, c, tmp.data, fc, (size_t)tmp.w * tmp.h);
    nrf_image_free(&tmp);
    return NRF_OK;
}

static nrf_status image_read(nrf_image *out, const char *path, int want_c, int info_only,
                             int keep16) {
    memset(out, 0, sizeof *out);
    if (want_c < 0 || want_c > 4)
        return nrf_fail(NRF_ERR_ARG, "%s: bad channel count %d", path, want_c);
    FILE *f = fopen(path, "rb");
    if (!f) return nrf_fail(NRF_ERR_IO, "%s: cannot open: %s", path, strerror(errno));
    /* A FIFO or a device (a dataset entry pointing at /dev/stdin) would block or never end. */
    struct stat st;
    if (fstat(fileno(f), &st) != 0 || !S_ISREG(st.st_mode)) {
        fclose(f);
        return nrf_fail(NRF_ERR_FORMAT, "%s: not a regular file", path);
    }
    unsigned char sig[8] = {0};
    size_t n = fread(sig, 1, 8, f);
    rewind(f);
    nrf_status s;
    if (n == 8 && !png_sig_cmp(sig, 0, 8))
        s = read_png(out, path, f, want_c, info_only, keep16);
    else if (keep16)
        s = nrf_fail(NRF_ERR_FORMAT, "%s: not a PNG file", path);
    else if (n >= 3 && sig[0] == 0xFF && sig[1] == 0xD8 && sig[2] == 0xFF)
        s = read_jpeg(out, path, f, want_c, info_only);
    else
        s = nrf_fail(NRF_ERR_FORMAT, "%s: not a PNG or JPEG file", path);
    fclose(f);
    return s;
}

nrf_status nrf_image_read(nrf_image *out, const char *path, int want_c) {
    return image_read(out, path, want_c, 0, 0);
}

nrf_status nrf_image_read_u16(const char *path, uint16_t **data, int *w, int *h) {
    nrf_image img;
    *data = NULL;
    NRF_TRY(image_read(&img, path, 0, 0, 1));
    *data = (uint16_t *)img.data; /* 2 bytes per pixel, host order, from nrf_image_alloc */
    *w = img.w, *h = img.h;
    return NRF_OK;
}

nrf_status nrf_image_size(const char *path, int *w, int *h) {
    nrf_image img;
    NRF_TRY(image_read(&img, path, 0, 1, 0));
    *w = img.w, *h = img.h;
    return NRF_OK;
}

nrf_status nrf_image_write_png(const char *path, const nrf_image *img) {
    if (!img->data || img->w <= 0 || img->h <= 0 || img->c < 1 || img->c > 4)
        return nrf_fail(NRF_ERR_ARG, "%s: invalid image to write", path);
    png_image im;
    memset(&im, 0, sizeof im);
    im.version = PNG_IMAGE_VERSION;
    im.width = (png_uint_32)img->w;
    im.height = (png_uint_32)img->h;
    static const png_uint_32 fmts[5] = {0, PNG_FORMAT_GRAY, PNG_FORMAT_GA, PNG_FORMAT_RGB,
                                        PNG_FORMAT_RGBA};
    im.format = fmts[img->c];
    nrf_atomic_file af;
    NRF_TRY(nrf_atomic_open(&af, path));
    errno = 0;
    if (!png_image_write_to_stdio(&im, af.f, 0, img->data, 0, NULL)) {
        int e = ferror(af.f) ? errno : 0;
        nrf_atomic_abort(&af);
        return nrf_fail(NRF_ERR_IO, "%s: PNG write failed: %s", path, e ? strerror(e) : im.message);
    }
    return nrf_atomic_commit(&af);
}

nrf_status nrf_image_write_png16(const char *path, const uint16_t *data, int w, int h, int c) {
    if (!data || w <= 0 || h <= 0 || too_big((unsigned)w, (unsigned)h) || c < 1 || c > 4)
        return nrf_fail(NRF_ERR_ARG, "%s: invalid image to write", path);
    static const int types[5] = {0, PNG_COLOR_TYPE_GRAY, PNG_COLOR_TYPE_GRAY_ALPHA,
                                 PNG_COLOR_TYPE_RGB, PNG_COLOR_TYPE_RGB_ALPHA};
    size_t row_n = (size_t)w * c;
    png_bytep row = malloc(row_n * 2);
    if (!row) return nrf_fail(NRF_ERR_NOMEM, "%s: out of memory", path);
    nrf_atomic_file af;
    nrf_status s = nrf_atomic_open(&af, path);
    if (s != NRF_OK) {
        free(row);
        return s;
    }
    struct png_err perr = {{0}};
    png_structp p =
        png_create_write_struct(PNG_LIBPNG_VER_STRING, &perr, png_error_fn, png_warn_fn);
    png_infop info = p ? png_create_info_struct(p) : NULL;
    if (!p || !info) {
        png_destroy_write_struct(&p, NULL);
        free(row);
        nrf_atomic_abort(&af);
        return nrf_fail(NRF_ERR_NOMEM, "%s: out of memory", path);
    }
    if (setjmp(png_jmpbuf(p))) {
        png_destroy_write_struct(&p, &info);
        free(row);
        nrf_atomic_abort(&af);
        return nrf_fail(NRF_ERR_IO, "%s: PNG write failed: %s", path, perr.msg);
    }
    png_init_io(p, af.f);
    png_set_IHDR(p, info, (png_uint_32)w, (png_uint_32)h, 16, types[c], PNG_INTERLACE_NONE,
                 PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
    png_write_info(p, info);
    for (int y = 0; y < h; y++) {
        const uint16_t *src = data + (size_t)y * row_n;
        for (size_t i = 0; i < row_n; i++) { /* PNG samples are big-endian */
            row[2 * i] = (png_byte)(src[i] >> 8);
            row[2 * i + 1] = (png_byte)(src[i] & 0xFF);
        }
        png_write_row(p, row);
    }
    png_write_end(p, NULL);
    png_destroy_write_struct(&p, &info);
    free(row);
    return nrf_atomic_commit(&af);
}

/* --- outputs of rendered views (float buffers to PNG) ------------------------------------- */

static uint8_t to_u8(float v) {
    if (!(v > 0.0f)) return 0;
    if (v >= 1.0f) return 255;
    return (uint8_t)(v * 255.0f + 0.5f);
}

nrf_status nrf_write_rgb_png(const char *path, const float *rgb, int w, int h) {
    nrf_image img;
    NRF_TRY(nrf_image_alloc(&img, w, h, 3));
    for (size_t i = 0; i < (size_t)w * h * 3; i++) img.data[i] = to_u8(rgb[i]);
    nrf_status s = nrf_image_write_png(path, &img);
    nrf_image_free(&img);
    return s;
}

nrf_status nrf_write_depth_png(const char *path, const float *depth, const float *opacity, int w,
                               int h, float near, float far) {
    nrf_image img;
    NRF_TRY(nrf_image_alloc(&img, w, h, 1));
    for (size_t i = 0; i < (size_t)w * h; i++) {
        float a = opacity[i];
        /* expected depth of the visible part, normalised by opacity */
        float z = a > 1e-4f ? depth[i] / a : far;
        float v = 1.0f - (z - near) / (far - near);
        img.data[i] = a > 0.5f ? to_u8(v) : 0;
    }
    nrf_status s = nrf_image_write_png(path, &img);
    nrf_image_free(&img);
    return s;
}

float nrf_depth16_scale(float far) {
    return (far > 0 ? far : 1.0f) / 65535.0f;
}

/* Depth of the visible part of pixel i, or -1 when it has none. */
static float pixel_depth(const float *depth, const float *opacity, size_t i) {
    float a = opacity[i];
    if (!(a > NRF_DEPTH_OPACITY_MIN)) return -1.0f;
    float z = depth[i] / a;
    return z > 0 ? z : 0.0f;
}

nrf_status nrf_write_depth16_png(const char *path, const float *depth, const float *opacity, int w,
                                 int h, float scale) {
    size_t n = (size_t)w * h;
    uint16_t *v = malloc(sizeof(uint16_t) * (n ? n : 1));
    if (!v) return nrf_fail(NRF_ERR_NOMEM, "%s: out of memory", path);
    for (size_t i = 0; i < n; i++) {
        float z = pixel_depth(depth, opacity, i);
        if (z < 0) {
            v[i] = 0;
            continue;
        }
        double q = floor((double)z / scale + 0.5);
        v[i] = (uint16_t)(q < 1 ? 1 : q > 65535 ? 65535 : q);
    }
    nrf_status s = nrf_image_write_png16(path, v, w, h, 1);
    free(v);
    return s;
}

nrf_status nrf_write_depth_scale_json(const char *path, float scale, float near, float far) {
    char buf[512];
    int n = snprintf(buf, sizeof buf,
                     "{\"scale_m_per_unit\": %.9g, \"near\": %.9g, \"far\": %.9g, \"invalid\": 0, "
                     "\"depth\": \"ray_distance\", \"opacity_min\": %g}\n",
                     scale, near, far, NRF_DEPTH_OPACITY_MIN);
    return nrf_write_file_atomic(path, buf, (size_t)n);
}

void nrf_turbo(float v, uint8_t rgb[3]) {
    /* Turbo (Anton Mikhailov) as fitted by Ruofei Du, Google, Apache-2.0 */
    static const double k4[3][4] = {{0.13572138, 4.61539260, -42.66032258, 132.13108234},
                                    {0.09140261, 2.19418839, 4.84296658, -14.18503333},
                                    {0.10667330, 12.64194608, -60.58204836, 110.36276771}};
    static const double k2[3][2] = {
        {-152.94239396, 59.28637943}, {4.27729857, 2.82956604}, {-89.90310912, 27.34824973}};
    double x = v > 0 ? (v < 1 ? v : 1) : 0, x2 = x * x, x3 = x2 * x, x4 = x2 * x2, x5 = x4 * x;
    for (int c = 0; c < 3; c++) {
        double r =
            k4[c][0] + k4[c][1] * x + k4[c][2] * x2 + k4[c][3] * x3 + k2[c][0] * x4 + k2[c][1] * x5;
        rgb[c] = r <= 0 ? 0 : r >= 1 ? 255 : (uint8_t)(r * 255.0 + 0.5);
    }
}

nrf_status nrf_write_depth_preview_png(const char *path, const float *depth, const float *opacity,
                                       int w, int h, float near, float far) {
    nrf_image img;
    NRF_TRY(nrf_image_alloc(&img, w, h, 3));
    float n0 = near > 1e-6f ? near : 1e-6f, f0 = far > n0 ? far : 2 * n0;
    float inv_n = 1.0f / n0, inv_f = 1.0f / f0;
    for (size_t i = 0; i < (size_t)w * h; i++) {
        float z = pixel_depth(depth, opacity, i);
        uint8_t *px = img.data + 3 * i;
        if (z < 0) {
            px[0] = px[1] = px[2] = 0;
            continue;
        }
        float t = (1.0f / (z > n0 ? z : n0) - inv_f) / (inv_n - inv_f);
        nrf_turbo(t, px);
    }
    nrf_status s = nrf_image_write_png(path, &img);
    nrf_image_free(&img);
    return s;
}

nrf_status nrf_write_opacity_png(const char *path, const float *opacity, int w, int h) {
    nrf_image img;
    NRF_TRY(nrf_image_alloc(&img, w, h, 1));
    for (size_t i = 0; i < (size_t)w * h; i++) img.data[i] = to_u8(opacity[i]);
    nrf_status s = nrf_image_write_png(path, &img);
    nrf_image_free(&img);
    return s;
}
