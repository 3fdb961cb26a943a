/* Image reading (PNG/JPEG, all colour types and depths, corrupt inputs), the Blender loader
 * (round trip, compositing, downscale, bad inputs) and camera rays. All files live in a mkdtemp
 * folder that is removed at the end. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "nrf_test.h"

#include "core/status.h"
#include "io/image.h"
#include "scene/camera.h"
#include "scene/dataset.h"
#include "scene/load.h"

#include <ftw.h>
#include <jpeglib.h>
#include <math.h>
#include <png.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <zlib.h>

/* Paths here are short (a mkdtemp folder plus a few names); the buffers are generous. */
#pragma GCC diagnostic ignored "-Wformat-truncation"

static char g_dir[4096];

static int rm_cb(const char *path, const struct stat *sb, int flag, struct FTW *ftw) {
    (void)sb;
    (void)flag;
    (void)ftw;
    return remove(path);
}

static int setup_dir(void **state) {
    (void)state;
    const char *base = getenv("TMPDIR");
    snprintf(g_dir, sizeof g_dir, "%s/nrf_loader_XXXXXX", base && *base ? base : "/tmp");
    if (!mkdtemp(g_dir)) return -1;
    return 0;
}

static int teardown_dir(void **state) {
    (void)state;
    nftw(g_dir, rm_cb, 16, FTW_DEPTH | FTW_PHYS);
    return 0;
}

/* g_dir + "/" + name */
static const char *tpath(char *buf, size_t cap, const char *name) {
    snprintf(buf, cap, "%s/%s", g_dir, name);
    return buf;
}

static void write_bytes(const char *path, const void *data, size_t n) {
    FILE *f = fopen(path, "wb");
    assert_non_null(f);
    if (n) assert_int_equal(fwrite(data, 1, n, f), n);
    assert_int_equal(fclose(f), 0);
}

static uint8_t *read_bytes(const char *path, size_t *n) {
    FILE *f = fopen(path, "rb");
    assert_non_null(f);
    fseek(f, 0, SEEK_END);
    long len = ftell(f);
    assert_true(len > 0);
    fseek(f, 0, SEEK_SET);
    uint8_t *b = malloc((size_t)len);
    assert_non_null(b);
    assert_int_equal(fread(b, 1, (size_t)len, f), (size_t)len);
    fclose(f);
    *n = (size_t)len;
    return b;
}

static void mkdir_p(const char *path) {
    if (mkdir(path, 0755) != 0) {
        struct stat st;
        assert_int_equal(stat(path, &st), 0);
        assert_true(S_ISDIR(st.st_mode));
    }
}

/* ---------------------------------------------------------------- writers (libpng, libjpeg) */

/* Writes a PNG with libpng directly. rows: h rows of rowbytes each in PNG's own layout
 * (16-bit samples big-endian, low bit depths packed). */
static void write_png_raw(const char *path, int w, int h, int color_type, int bit_depth,
                          const uint8_t *rows, size_t rowbytes, const png_color *pal, int npal,
                          const uint8_t *trns, int ntrns) {
    FILE *f = fopen(path, "wb");
    assert_non_null(f);
    png_structp p = png_create_write_struct(PNG_LIBPNG_VER_STRING, NULL, NULL, NULL);
    assert_non_null(p);
    png_infop info = png_create_info_struct(p);
    assert_non_null(info);
    if (setjmp(png_jmpbuf(p))) {
        png_destroy_write_struct(&p, &info);
        fclose(f);
        fail_msg("libpng failed writing %s", path);
    }
    png_init_io(p, f);
    png_set_IHDR(p, info, (png_uint_32)w, (png_uint_32)h, bit_depth, color_type, PNG_INTERLACE_NONE,
                 PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
    if (pal) png_set_PLTE(p, info, pal, npal);
    if (trns) png_set_tRNS(p, info, trns, ntrns, NULL);
    png_write_info(p, info);
    for (int y = 0; y < h; y++) png_write_row(p, rows + (size_t)y * rowbytes);
    png_write_end(p, NULL);
    png_destroy_write_struct(&p, &info);
    assert_int_equal(fclose(f), 0);
}

static void write_jpeg_raw(const char *path, int w, int h, int comps, const uint8_t *px,
                           int quality) {
    FILE *f = fopen(path, "wb");
    assert_non_null(f);
    struct jpeg_compress_struct c;
    struct jpeg_error_mgr jerr;
    c.err = jpeg_std_error(&jerr);
    jpeg_create_compress(&c);
    jpeg_stdio_dest(&c, f);
    c.image_width = (JDIMENSION)w;
    c.image_height = (JDIMENSION)h;
    c.input_components = comps;
    c.in_color_space = comps == 1 ? JCS_GRAYSCALE : JCS_RGB;
    jpeg_set_defaults(&c);
    jpeg_set_quality(&c, quality, TRUE);
    for (int k = 0; k < c.num_components; k++)
        c.comp_info[k].h_samp_factor = c.comp_info[k].v_samp_factor = 1; /* no subsampling */
    jpeg_start_compress(&c, TRUE);
    while (c.next_scanline < c.image_height) {
        JSAMPROW row = (JSAMPROW)(px + (size_t)c.next_scanline * w * comps);
        jpeg_write_scanlines(&c, &row, 1);
    }
    jpeg_finish_compress(&c);
    jpeg_destroy_compress(&c);
    assert_int_equal(fclose(f), 0);
}

/* Straight-alpha 8-bit image of c channels through libpng. */
static void write_png8(const char *path, int w, int h, int c, const uint8_t *px) {
    static const int ct[5] = {0, PNG_COLOR_TYPE_GRAY, PNG_COLOR_TYPE_GRAY_ALPHA, PNG_COLOR_TYPE_RGB,
                              PNG_COLOR_TYPE_RGB_ALPHA};
    write_png_raw(path, w, h, ct[c], 8, px, (size_t)w * c, NULL, 0, NULL, 0);
}

/* --------------------------------------------------------------------- expected conversion */

/* Expected want_c pixel from a file pixel of sc channels (grey replicated, alpha 255). */
static void expect_px(const int *s, int sc, int dc, int *d) {
    int r, g, b, a;
    if (sc <= 2)
        r = g = b = s[0];
    else
        r = s[0], g = s[1], b = s[2];
    a = sc == 2 ? s[1] : sc == 4 ? s[3] : 255;
    if (dc == 0 || dc == sc) {
        for (int k = 0; k < sc; k++) d[k] = s[k];
        return;
    }
    d[0] = r, d[1] = g, d[2] = b;
    if (dc == 4) d[3] = a;
}

static int val8(int x, int y, int c) {
    return (x * 53 + y * 91 + c * 37 + 7) & 255;
}
static int val16(int x, int y, int c) {
    return (x * 13007 + y * 20011 + c * 7919 + 123) & 0xffff;
}

static const char *const ct_names[5] = {"", "grey", "grey+alpha", "rgb", "rgba"};

/* ---------------------------------------------------------------------------- image tests */

static void check_read_png_depth(int depth) {
    enum { W = 5, H = 3 };
    static const int ct[5] = {0, PNG_COLOR_TYPE_GRAY, PNG_COLOR_TYPE_GRAY_ALPHA, PNG_COLOR_TYPE_RGB,
                              PNG_COLOR_TYPE_RGB_ALPHA};
    for (int sc = 1; sc <= 4; sc++) {
        int bps = depth / 8;
        uint8_t rows[W * H * 4 * 2];
        for (int y = 0; y < H; y++)
            for (int x = 0; x < W; x++)
                for (int c = 0; c < sc; c++) {
                    uint8_t *q = rows + ((size_t)(y * W + x) * sc + c) * bps;
                    if (depth == 8)
                        q[0] = (uint8_t)val8(x, y, c);
                    else {
                        int v = val16(x, y, c);
                        q[0] = (uint8_t)(v >> 8), q[1] = (uint8_t)(v & 255);
                    }
                }
        char path[4200], name[64];
        snprintf(name, sizeof name, "png%d_%d.png", depth, sc);
        tpath(path, sizeof path, name);
        write_png_raw(path, W, H, ct[sc], depth, rows, (size_t)W * sc * bps, NULL, 0, NULL, 0);
        static const int wants[3] = {0, 3, 4};
        for (int wi = 0; wi < 3; wi++) {
            int want = wants[wi];
            nrf_image img;
            nrf_status s = nrf_image_read(&img, path, want);
            if (s != NRF_OK) fail_msg("%s: %s", path, nrf_last_error());
            int dc = want ? want : sc;
            assert_int_equal(img.w, W);
            assert_int_equal(img.h, H);
            assert_int_equal(img.c, dc);
            for (int y = 0; y < H; y++)
                for (int x = 0; x < W; x++) {
                    int src[4], exp[4];
                    for (int c = 0; c < sc; c++)
                        src[c] = depth == 8 ? val8(x, y, c) : (int)lrint(val16(x, y, c) / 257.0);
                    expect_px(src, sc, want, exp);
                    int synthetic_alpha = (dc == 4 && (sc == 1 || sc == 3));
                    for (int c = 0; c < dc; c++) {
                        int got = img.data[((size_t)y * W + x) * dc + c];
                        int tol = (depth == 16 && !(synthetic_alpha && c == 3)) ? 1 : 0;
                        if (abs(got - exp[c]) > tol)
                            fail_msg("%d-bit %s want_c %d: pixel (%d,%d) channel %d is %d, "
                                     "expected %d",
                                     depth, ct_names[sc], want, x, y, c, got, exp[c]);
                    }
                }
            nrf_image_free(&img);
            assert_null(img.data);
        }
    }
}

static void test_png_8bit(void **state) {
    (void)state;
    check_read_png_depth(8);
}

static void test_png_16bit(void **state) {
    (void)state;
    check_read_png_depth(16);
}

static void test_png_palette_and_low_depth(void **state) {
    (void)state;
    char path[4200];
    static const png_color pal[6] = {{10, 20, 30}, {250, 0, 5},     {0, 255, 0},
                                     {70, 80, 90}, {255, 255, 255}, {1, 2, 3}};
    static const uint8_t trns[3] = {0, 100, 200};
    enum { W = 7, H = 2 };
    uint8_t idx[W * H];
    for (int i = 0; i < W * H; i++) idx[i] = (uint8_t)((i * 5 + 1) % 6);

    /* 8-bit palette with tRNS: RGBA */
    write_png_raw(tpath(path, sizeof path, "pal8.png"), W, H, PNG_COLOR_TYPE_PALETTE, 8, idx, W,
                  pal, 6, trns, 3);
    nrf_image img;
    assert_int_equal(nrf_image_read(&img, path, 0), NRF_OK);
    assert_int_equal(img.c, 4);
    assert_int_equal(img.w, W);
    assert_int_equal(img.h, H);
    for (int i = 0; i < W * H; i++) {
        const png_color *e = &pal[idx[i]];
        assert_int_equal(img.data[i * 4 + 0], e->red);
        assert_int_equal(img.data[i * 4 + 1], e->green);
        assert_int_equal(img.data[i * 4 + 2], e->blue);
        assert_int_equal(img.data[i * 4 + 3], idx[i] < 3 ? trns[idx[i]] : 255);
    }
    nrf_image_free(&img);
    assert_int_equal(nrf_image_read(&img, path, 3), NRF_OK);
    assert_int_equal(img.c, 3);
    for (int i = 0; i < W * H; i++) {
        assert_int_equal(img.data[i * 3 + 0], pal[idx[i]].red);
        assert_int_equal(img.data[i * 3 + 2], pal[idx[i]].blue);
    }
    nrf_image_free(&img);

    /* 4-bit palette without tRNS: RGB */
    uint8_t packed[H][(W + 1) / 2];
    memset(packed, 0, sizeof packed);
    for (int y = 0; y < H; y++)
        for (int x = 0; x < W; x++)
            packed[y][x / 2] |= (uint8_t)(idx[y * W + x] << (x % 2 ? 0 : 4));
    write_png_raw(tpath(path, sizeof path, "pal4.png"), W, H, PNG_COLOR_TYPE_PALETTE, 4,
                  &packed[0][0], sizeof packed[0], pal, 6, NULL, 0);
    assert_int_equal(nrf_image_read(&img, path, 0), NRF_OK);
    assert_int_equal(img.c, 3);
    for (int i = 0; i < W * H; i++) {
        assert_int_equal(img.data[i * 3 + 0], pal[idx[i]].red);
        assert_int_equal(img.data[i * 3 + 1], pal[idx[i]].green);
        assert_int_equal(img.data[i * 3 + 2], pal[idx[i]].blue);
    }
    nrf_image_free(&img);
    assert_int_equal(nrf_image_read(&img, path, 4), NRF_OK);
    assert_int_equal(img.c, 4);
    for (int i = 0; i < W * H; i++) {
        assert_int_equal(img.data[i * 4 + 1], pal[idx[i]].green);
        assert_int_equal(img.data[i * 4 + 3], 255);
    }
    nrf_image_free(&img);

    /* 1-bit grey: 0 -> 0, 1 -> 255 */
    uint8_t bits[H][1] = {{0xA5}, {0x3C}};
    write_png_raw(tpath(path, sizeof path, "grey1.png"), 8, H, PNG_COLOR_TYPE_GRAY, 1, &bits[0][0],
                  1, NULL, 0, NULL, 0);
    assert_int_equal(nrf_image_read(&img, path, 0), NRF_OK);
    assert_int_equal(img.c, 1);
    assert_int_equal(img.w, 8);
    for (int y = 0; y < H; y++)
        for (int x = 0; x < 8; x++)
            assert_int_equal(img.data[y * 8 + x], (bits[y][0] >> (7 - x)) & 1 ? 255 : 0);
    nrf_image_free(&img);
}

static void test_jpeg(void **state) {
    (void)state;
    enum { W = 19, H = 11 }; /* not multiples of the 8x8 block */
    uint8_t rgb[W * H * 3], grey[W * H];
    for (int y = 0; y < H; y++)
        for (int x = 0; x < W; x++) {
            /* smooth gradients so that quality-98 JPEG stays close to the source */
            rgb[(y * W + x) * 3 + 0] = (uint8_t)(40 + x * 8);
            rgb[(y * W + x) * 3 + 1] = (uint8_t)(200 - y * 10);
            rgb[(y * W + x) * 3 + 2] = (uint8_t)(100 + x * 3 + y * 4);
            grey[y * W + x] = (uint8_t)(30 + x * 6 + y * 5);
        }
    const int tol = 8;
    char path[4200];
    write_jpeg_raw(tpath(path, sizeof path, "rgb.jpg"), W, H, 3, rgb, 98);
    static const int wants[3] = {0, 3, 4};
    for (int wi = 0; wi < 3; wi++) {
        nrf_image img;
        assert_int_equal(nrf_image_read(&img, path, wants[wi]), NRF_OK);
        int dc = wants[wi] ? wants[wi] : 3;
        assert_int_equal(img.w, W);
        assert_int_equal(img.h, H);
        assert_int_equal(img.c, dc);
        for (int i = 0; i < W * H; i++) {
            for (int c = 0; c < 3; c++)
                if (abs(img.data[i * dc + c] - rgb[i * 3 + c]) > tol)
                    fail_msg("rgb jpeg pixel %d channel %d: %d vs %d", i, c, img.data[i * dc + c],
                             rgb[i * 3 + c]);
            if (dc == 4) assert_int_equal(img.data[i * 4 + 3], 255);
        }
        nrf_image_free(&img);
    }
    write_jpeg_raw(tpath(path, sizeof path, "grey.jpg"), W, H, 1, grey, 98);
    for (int wi = 0; wi < 3; wi++) {
        nrf_image img;
        assert_int_equal(nrf_image_read(&img, path, wants[wi]), NRF_OK);
        int dc = wants[wi] ? wants[wi] : 1;
        assert_int_equal(img.c, dc);
        assert_int_equal(img.w, W);
        assert_int_equal(img.h, H);
        for (int i = 0; i < W * H; i++) {
            int g = img.data[i * dc];
            if (abs(g - grey[i]) > tol) fail_msg("grey jpeg pixel %d: %d vs %d", i, g, grey[i]);
            for (int c = 1; c < 3 && dc >= 3; c++) assert_int_equal(img.data[i * dc + c], g);
            if (dc == 4) assert_int_equal(img.data[i * 4 + 3], 255);
        }
        nrf_image_free(&img);
    }
}

static void test_write_png_round_trip(void **state) {
    (void)state;
    enum { W = 6, H = 5 };
    for (int c = 1; c <= 4; c++) {
        nrf_image img, back;
        assert_int_equal(nrf_image_alloc(&img, W, H, c), NRF_OK);
        for (int i = 0; i < W * H * c; i++) img.data[i] = (uint8_t)(i * 37 + c * 11);
        char path[4200], name[64];
        snprintf(name, sizeof name, "rt_%d.png", c);
        assert_int_equal(nrf_image_write_png(tpath(path, sizeof path, name), &img), NRF_OK);
        assert_int_equal(nrf_image_read(&back, path, 0), NRF_OK);
        assert_int_equal(back.w, W);
        assert_int_equal(back.h, H);
        assert_int_equal(back.c, c);
        assert_memory_equal(back.data, img.data, (size_t)W * H * c);
        nrf_image_free(&back);
        nrf_image_free(&img);
    }
    /* invalid arguments */
    nrf_image bad = {0};
    char path[4200];
    assert_int_equal(nrf_image_write_png(tpath(path, sizeof path, "bad.png"), &bad), NRF_ERR_ARG);
    nrf_image img;
    assert_int_equal(nrf_image_read(&img, path, 0), NRF_ERR_IO); /* nothing was written */
    assert_non_null(strstr(nrf_last_error(), path));
    assert_int_not_equal(nrf_image_read(&img, path, 5), NRF_OK);
    assert_int_not_equal(nrf_image_read(&img, path, -1), NRF_OK);
    assert_int_not_equal(nrf_image_alloc(&img, 0, 4, 3), NRF_OK);
    assert_int_not_equal(nrf_image_alloc(&img, 4, 4, 5), NRF_OK);
    assert_int_equal(nrf_image_alloc(&img, NRF_IMAGE_MAX_SIDE + 1, 1, 1), NRF_ERR_LIMIT);
}

/* Reads path expecting failure with the path in the message; returns the status. */
static nrf_status expect_read_error(const char *path, const char *what) {
    nrf_image img;
    memset(&img, 0xAB, sizeof img);
    nrf_status s = nrf_image_read(&img, path, 4);
    if (s == NRF_OK) {
        nrf_image_free(&img);
        fail_msg("%s: read succeeded on %s", what, path);
    }
    assert_null(img.data);
    if (!strstr(nrf_last_error(), path))
        fail_msg("%s: message '%s' does not name %s", what, nrf_last_error(), path);
    return s;
}

static void test_corrupt_images(void **state) {
    (void)state;
    char path[4200], src[4200];
    write_bytes(tpath(path, sizeof path, "empty.png"), "", 0);
    assert_int_equal(expect_read_error(path, "empty"), NRF_ERR_FORMAT);
    expect_read_error(tpath(path, sizeof path, "does_not_exist.png"), "missing");

    uint8_t junk[1000];
    uint32_t st = 12345;
    for (size_t i = 0; i < sizeof junk; i++)
        junk[i] = (uint8_t)((st = st * 1664525u + 1013904223u) >> 24);
    write_bytes(tpath(path, sizeof path, "junk.png"), junk, sizeof junk);
    assert_int_equal(expect_read_error(path, "random bytes"), NRF_ERR_FORMAT);
    /* random bytes behind a valid PNG signature / JPEG SOI */
    static const uint8_t sig[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
    memcpy(junk, sig, 8);
    write_bytes(tpath(path, sizeof path, "junk_sig.png"), junk, sizeof junk);
    assert_int_equal(expect_read_error(path, "PNG signature + junk"), NRF_ERR_FORMAT);
    junk[0] = 0xFF, junk[1] = 0xD8, junk[2] = 0xFF;
    write_bytes(tpath(path, sizeof path, "junk_soi.jpg"), junk, sizeof junk);
    assert_int_equal(expect_read_error(path, "JPEG SOI + junk"), NRF_ERR_FORMAT);

    /* truncated PNG: a noisy 32x32 RGBA image (large IDAT), cut at many lengths */
    enum { W = 32, H = 32 };
    uint8_t px[W * H * 4];
    for (size_t i = 0; i < sizeof px; i++)
        px[i] = (uint8_t)((st = st * 1664525u + 1013904223u) >> 24);
    write_png8(tpath(src, sizeof src, "full.png"), W, H, 4, px);
    size_t n;
    uint8_t *full = read_bytes(src, &n);
    assert_true(n > 1000);
    nrf_image ok;
    assert_int_equal(nrf_image_read(&ok, src, 4), NRF_OK);
    assert_memory_equal(ok.data, px, sizeof px);
    nrf_image_free(&ok);
    size_t cuts[] = {1,  7,   8,     12,      16,     29,     33,    37,   41,
                     60, 200, n / 2, n - 100, n - 13, n - 12, n - 8, n - 1};
    for (size_t k = 0; k < sizeof cuts / sizeof *cuts; k++) {
        char name[64], what[64];
        snprintf(name, sizeof name, "trunc_%zu.png", cuts[k]);
        snprintf(what, sizeof what, "PNG truncated to %zu of %zu bytes", cuts[k], n);
        write_bytes(tpath(path, sizeof path, name), full, cuts[k]);
        assert_int_equal(expect_read_error(path, what), NRF_ERR_FORMAT);
    }
    /* a flipped byte in the middle of IDAT (CRC mismatch) */
    full[n / 2] ^= 0x55;
    write_bytes(tpath(path, sizeof path, "badcrc.png"), full, n);
    assert_int_equal(expect_read_error(path, "PNG with a corrupted IDAT byte"), NRF_ERR_FORMAT);
    free(full);

    /* truncated JPEG */
    uint8_t rgb[W * H * 3];
    for (size_t i = 0; i < sizeof rgb; i++)
        rgb[i] = (uint8_t)((st = st * 1664525u + 1013904223u) >> 24);
    write_jpeg_raw(tpath(src, sizeof src, "full.jpg"), W, H, 3, rgb, 90);
    full = read_bytes(src, &n);
    assert_true(n > 1000);
    assert_int_equal(nrf_image_read(&ok, src, 3), NRF_OK);
    nrf_image_free(&ok);
    size_t jcuts[] = {3, 4, 20, 100, 300, n / 2, n - 200, n - 2};
    for (size_t k = 0; k < sizeof jcuts / sizeof *jcuts; k++) {
        char name[64], what[64];
        snprintf(name, sizeof name, "trunc_%zu.jpg", jcuts[k]);
        snprintf(what, sizeof what, "JPEG truncated to %zu of %zu bytes", jcuts[k], n);
        write_bytes(tpath(path, sizeof path, name), full, jcuts[k]);
        assert_int_equal(expect_read_error(path, what), NRF_ERR_FORMAT);
    }
    /* JPEG whose SOF claims 60000x60000: a limit error from the header alone */
    size_t sof = 0;
    for (size_t i = 2; i + 9 < n && !sof; i++)
        if (full[i] == 0xFF && full[i + 1] == 0xC0) sof = i;
    assert_true(sof > 0);
    full[sof + 5] = 0xEA, full[sof + 6] = 0x60; /* height 60000 */
    full[sof + 7] = 0xEA, full[sof + 8] = 0x60; /* width 60000 */
    write_bytes(tpath(path, sizeof path, "huge.jpg"), full, n);
    assert_int_equal(expect_read_error(path, "JPEG claiming 60000x60000"), NRF_ERR_LIMIT);
    free(full);
}

static void put_be32(uint8_t *p, uint32_t v) {
    p[0] = (uint8_t)(v >> 24), p[1] = (uint8_t)(v >> 16), p[2] = (uint8_t)(v >> 8),
    p[3] = (uint8_t)v;
}

/* Appends a chunk (length, type, data, CRC over type+data) at buf + *len. */
static void put_chunk(uint8_t *buf, size_t *len, const char *type, const uint8_t *data,
                      uint32_t n) {
    uint8_t *p = buf + *len;
    put_be32(p, n);
    memcpy(p + 4, type, 4);
    if (n) memcpy(p + 8, data, n);
    uLong crc = crc32(0L, Z_NULL, 0);
    crc = crc32(crc, p + 4, 4 + n);
    put_be32(p + 8 + n, (uint32_t)crc);
    *len += 12 + n;
}

static void write_png_header_only(const char *path, uint32_t w, uint32_t h) {
    uint8_t buf[256];
    size_t len = 0;
    static const uint8_t sig[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
    memcpy(buf, sig, 8);
    len = 8;
    uint8_t ihdr[13];
    put_be32(ihdr, w);
    put_be32(ihdr + 4, h);
    ihdr[8] = 8;  /* bit depth */
    ihdr[9] = 6;  /* RGBA */
    ihdr[10] = 0; /* deflate */
    ihdr[11] = 0; /* filter */
    ihdr[12] = 0; /* no interlace */
    put_chunk(buf, &len, "IHDR", ihdr, 13);
    /* a tiny valid zlib stream (not enough data for the claimed size) */
    uint8_t raw[16] = {0}, z[64];
    uLongf zn = sizeof z;
    assert_int_equal(compress(z, &zn, raw, sizeof raw), Z_OK);
    put_chunk(buf, &len, "IDAT", z, (uint32_t)zn);
    put_chunk(buf, &len, "IEND", NULL, 0);
    write_bytes(path, buf, len);
}

static void test_png_size_limits(void **state) {
    (void)state;
    char path[4200];
    write_png_header_only(tpath(path, sizeof path, "huge.png"), 100000, 100000);
    assert_int_equal(expect_read_error(path, "PNG claiming 100000x100000"), NRF_ERR_LIMIT);
    write_png_header_only(tpath(path, sizeof path, "wide.png"), NRF_IMAGE_MAX_SIDE + 1, 1);
    assert_int_equal(expect_read_error(path, "PNG wider than the side limit"), NRF_ERR_LIMIT);
    /* within the side limit but over the pixel limit */
    write_png_header_only(tpath(path, sizeof path, "many.png"), NRF_IMAGE_MAX_SIDE,
                          NRF_IMAGE_MAX_SIDE);
    assert_true((unsigned long long)NRF_IMAGE_MAX_SIDE * NRF_IMAGE_MAX_SIDE > NRF_IMAGE_MAX_PIXELS);
    assert_int_equal(expect_read_error(path, "PNG over the pixel limit"), NRF_ERR_LIMIT);
    /* a header for a small image whose data is missing: a format error */
    write_png_header_only(tpath(path, sizeof path, "short.png"), 64, 64);
    assert_int_equal(expect_read_error(path, "PNG with too little data"), NRF_ERR_FORMAT);
}

/* ------------------------------------------------------------------------- Blender loader */

static void mat_json(char *buf, size_t cap, const double m[16]) {
    snprintf(buf, cap,
             "[[%.17g,%.17g,%.17g,%.17g],[%.17g,%.17g,%.17g,%.17g],[%.17g,%.17g,%.17g,%.17g],"
             "[%.17g,%.17g,%.17g,%.17g]]",
             m[0], m[1], m[2], m[3], m[4], m[5], m[6], m[7], m[8], m[9], m[10], m[11], m[12], m[13],
             m[14], m[15]);
}

/* Rotation about axis (unit) by angle, translation t. */
static void rigid(double m[16], const double ax[3], double ang, const double t[3]) {
    double c = cos(ang), s = sin(ang), C = 1 - c, x = ax[0], y = ax[1], z = ax[2];
    double r[9] = {x * x * C + c,     x * y * C - z * s, x * z * C + y * s,
                   y * x * C + z * s, y * y * C + c,     y * z * C - x * s,
                   z * x * C - y * s, z * y * C + x * s, z * z * C + c};
    for (int i = 0; i < 3; i++) {
        for (int j = 0; j < 3; j++) m[i * 4 + j] = r[i * 3 + j];
        m[i * 4 + 3] = t[i];
    }
    m[12] = m[13] = m[14] = 0;
    m[15] = 1;
}

enum { DW = 4, DH = 4, DN = 3 };
static uint8_t g_rgba[DN][DH][DW][4]; /* straight-alpha source pixels of the round-trip dataset */
static double g_c2w[DN][16];
static const double g_angle = 0.8;

/* 2x2 blocks whose alpha sums are multiples of 4, so the downscaled alpha is exact */
static const int g_alpha[2][4][4] = {
    {{0, 128, 255, 1}, {17, 200, 3, 100}, {255, 255, 255, 255}, {250, 2, 9, 7}},
    {{0, 0, 0, 0}, {128, 128, 127, 129}, {1, 2, 3, 2}, {64, 64, 64, 64}}};

static void write_json(const char *dir, const char *name, const char *text) {
    char path[4200];
    snprintf(path, sizeof path, "%s/%s", dir, name);
    write_bytes(path, text, strlen(text));
}

/* DIR/transforms_train.json (and the same as transforms_test.json) + train/r_{0,1,2}.png: frames 0
 * and 1 RGBA with partial alpha
 * ("./train/r_0" without extension, "train/r_1.png" with), frame 2 RGB ("./train/r_2"). */
static void make_dataset(const char *dir) {
    char sub[4200], path[4300];
    snprintf(sub, sizeof sub, "%s/train", dir);
    mkdir_p(dir);
    mkdir_p(sub);
    for (int k = 0; k < DN; k++) {
        for (int y = 0; y < DH; y++)
            for (int x = 0; x < DW; x++) {
                for (int c = 0; c < 3; c++)
                    g_rgba[k][y][x][c] = (uint8_t)((x * 61 + y * 37 + c * 83 + k * 29 + 11) % 256);
                int blk = (y / 2) * 2 + x / 2, in = (y % 2) * 2 + x % 2;
                g_rgba[k][y][x][3] = (uint8_t)(k < 2 ? g_alpha[k][blk][in] : 255);
            }
        snprintf(path, sizeof path, "%s/r_%d.png", sub, k);
        if (k < 2)
            write_png8(path, DW, DH, 4, &g_rgba[k][0][0][0]);
        else {
            uint8_t rgb[DH * DW * 3];
            for (int i = 0; i < DW * DH; i++)
                for (int c = 0; c < 3; c++) rgb[i * 3 + c] = (&g_rgba[k][0][0][0])[i * 4 + c];
            write_png8(path, DW, DH, 3, rgb);
        }
    }
    static const double ax0[3] = {0, 0, 1}, t0[3] = {0, 0, 4};
    static const double ax1[3] = {0.6, 0.8, 0}, t1[3] = {1.5, -2.25, 3};
    double ax2[3] = {1, 2, 3}, t2[3] = {-4, 0.5, 0.125};
    double nrm = sqrt(14.0);
    for (int i = 0; i < 3; i++) ax2[i] /= nrm;
    rigid(g_c2w[0], ax0, 0.0, t0);
    rigid(g_c2w[1], ax1, 1.1, t1);
    rigid(g_c2w[2], ax2, -2.3, t2);
    char m[3][512], json[4096];
    for (int k = 0; k < DN; k++) mat_json(m[k], sizeof m[k], g_c2w[k]);
    snprintf(json, sizeof json,
             "{\"camera_angle_x\": %.17g, \"frames\": ["
             "{\"file_path\": \"./train/r_0\", \"rotation\": 0.1, \"transform_matrix\": %s},"
             "{\"file_path\": \"train/r_1.png\", \"transform_matrix\": %s},"
             "{\"file_path\": \"./train/r_2\", \"transform_matrix\": %s}]}\n",
             g_angle, m[0], m[1], m[2]);
    write_json(dir, "transforms_train.json", json);
    /* a test split of its own: every train view loads (no views are held out) */
    write_json(dir, "transforms_test.json", json);
}

static void test_blender_round_trip(void **state) {
    (void)state;
    char dir[4200];
    tpath(dir, sizeof dir, "ds");
    make_dataset(dir);
    nrf_load_opts o;
    nrf_load_opts_default(&o);
    nrf_dataset ds;
    nrf_status s = nrf_dataset_load_blender(&ds, dir, &o);
    if (s != NRF_OK) fail_msg("%s", nrf_last_error());
    assert_int_equal(ds.n, DN);
    assert_int_equal(ds.n_pixels, (size_t)DN * DW * DH);
    assert_int_equal(ds.has_alpha, 1);
    assert_string_equal(ds.name, "train");
    assert_true(ds.near == 2.0f && ds.far == 6.0f);
    double focal = 0.5 * DW / tan(0.5 * g_angle);
    for (int k = 0; k < DN; k++) {
        const nrf_camera *c = &ds.cams[k];
        assert_int_equal(c->w, DW);
        assert_int_equal(c->h, DH);
        assert_true(fabs(c->fx - focal) < 1e-5 * focal && fabs(c->fy - focal) < 1e-5 * focal);
        assert_true(c->cx == 0.5f * DW && c->cy == 0.5f * DH);
        for (int i = 0; i < 12; i++)
            if (fabs(c->c2w[i] - g_c2w[k][i]) > 1e-6)
                fail_msg("frame %d c2w[%d] = %g, expected %g", k, i, c->c2w[i], g_c2w[k][i]);
        assert_int_equal(ds.offset[k], (size_t)k * DW * DH * 4);
        for (int y = 0; y < DH; y++)
            for (int x = 0; x < DW; x++) {
                const uint8_t *p = ds.pixels + ds.offset[k] + ((size_t)y * DW + x) * 4;
                const uint8_t *q = g_rgba[k][y][x];
                for (int ch = 0; ch < 3; ch++) {
                    int exp = (int)floor(q[ch] * q[3] / 255.0 + 0.5);
                    if (p[ch] != exp)
                        fail_msg("frame %d (%d,%d) ch %d premultiplied %d, expected %d (%d*%d)", k,
                                 x, y, ch, p[ch], exp, q[ch], q[3]);
                }
                assert_int_equal(p[3], q[3]);
                for (int b = 0; b < 2; b++) {
                    float bg[3] = {1.0f - b, 1.0f - b, 1.0f - b}, out[3];
                    nrf_dataset_pixel(&ds, k, x, y, bg, out);
                    for (int ch = 0; ch < 3; ch++) {
                        double a = q[3] / 255.0, e = q[ch] / 255.0 * a + (1 - a) * bg[ch];
                        if (fabs(out[ch] - e) > 1.0 / 255 + 1e-6)
                            fail_msg("frame %d (%d,%d) on %s: %g vs straight-alpha %g", k, x, y,
                                     b ? "black" : "white", out[ch], e);
                    }
                }
            }
    }
    nrf_dataset_free(&ds);
    assert_null(ds.cams);

    /* --downscale 2: the 2x2 area average of the composited full-resolution image */
    o.downscale = 2;
    assert_int_equal(nrf_dataset_load_blender(&ds, dir, &o), NRF_OK);
    assert_int_equal(ds.n, DN);
    for (int k = 0; k < DN; k++) {
        const nrf_camera *c = &ds.cams[k];
        assert_int_equal(c->w, DW / 2);
        assert_int_equal(c->h, DH / 2);
        assert_true(fabs(c->fx - focal / 2) < 1e-5 * focal);
        assert_true(c->cx == 0.25f * DW && c->cy == 0.25f * DH);
        for (int y = 0; y < DH / 2; y++)
            for (int x = 0; x < DW / 2; x++)
                for (int b = 0; b < 2; b++) {
                    float bg[3] = {1.0f - b, 1.0f - b, 1.0f - b}, out[3];
                    nrf_dataset_pixel(&ds, k, x, y, bg, out);
                    for (int ch = 0; ch < 3; ch++) {
                        double e = 0;
                        for (int dy = 0; dy < 2; dy++)
                            for (int dx = 0; dx < 2; dx++) {
                                const uint8_t *q = g_rgba[k][2 * y + dy][2 * x + dx];
                                double a = q[3] / 255.0;
                                e += 0.25 * (q[ch] / 255.0 * a + (1 - a) * bg[ch]);
                            }
                        if (fabs(out[ch] - e) > 1.0 / 255 + 1e-6)
                            fail_msg("downscaled frame %d (%d,%d) ch %d on %s: %g vs %g", k, x, y,
                                     ch, b ? "black" : "white", out[ch], e);
                    }
                }
    }
    nrf_dataset_free(&ds);

    /* limit and explicit near/far */
    nrf_load_opts_default(&o);
    o.limit = 2;
    o.near = 0.5f;
    o.far = 9.0f;
    assert_int_equal(nrf_dataset_load_blender(&ds, dir, &o), NRF_OK);
    assert_int_equal(ds.n, 2);
    assert_true(ds.near == 0.5f && ds.far == 9.0f);
    nrf_dataset_free(&ds);
}

/* Loads dir (split train) with downscale f expecting failure that names `needle`. */
static void expect_load_error(const char *dir, int f, const char *needle, const char *what) {
    nrf_load_opts o;
    nrf_load_opts_default(&o);
    o.downscale = f;
    o.holdout_every = 0; /* no test file here: every frame is a train view, none held out */
    nrf_dataset ds;
    memset(&ds, 0x5A, sizeof ds);
    nrf_status s = nrf_dataset_load_blender(&ds, dir, &o);
    if (s == NRF_OK) {
        nrf_dataset_free(&ds);
        fail_msg("%s: loading succeeded", what);
    }
    assert_null(ds.cams);
    assert_null(ds.pixels);
    assert_null(ds.offset);
    assert_int_equal(ds.n, 0);
    const char *msg = nrf_last_error();
    if (!strstr(msg, needle)) fail_msg("%s: message '%s' does not name '%s'", what, msg, needle);
    if (strchr(msg, '\n')) fail_msg("%s: message '%s' has a newline", what, msg);
}

static void test_blender_bad_inputs(void **state) {
    (void)state;
    char dir[4200], json[4300], sub[4300], path[4400], img1[4400];
    tpath(dir, sizeof dir, "bad");
    snprintf(json, sizeof json, "%s/transforms_train.json", dir);
    snprintf(sub, sizeof sub, "%s/train", dir);
    mkdir_p(dir);
    mkdir_p(sub);

    /* no json at all */
    expect_load_error(dir, 1, json, "missing json");
    char nodir[4300];
    snprintf(nodir, sizeof nodir, "%s/nonexistent", dir);
    expect_load_error(nodir, 1, "nonexistent/transforms_train.json", "missing folder");

    uint8_t px[4 * 4 * 4], big[6 * 6 * 4];
    memset(px, 200, sizeof px);
    memset(big, 100, sizeof big);
    snprintf(path, sizeof path, "%s/r_0.png", sub);
    write_png8(path, 4, 4, 4, px);
    snprintf(img1, sizeof img1, "%s/r_1.png", sub);
    write_png8(img1, 4, 4, 4, px);
    snprintf(path, sizeof path, "%s/big.png", sub);
    write_png8(path, 6, 6, 4, big);
    snprintf(path, sizeof path, "%s/corrupt.png", sub);
    write_bytes(path, "\x89PNG\r\n\x1a\nnot really", 18);

#define ID "[[1,0,0,0],[0,1,0,0],[0,0,1,4],[0,0,0,1]]"
#define F0 "{\"file_path\":\"./train/r_0\",\"transform_matrix\":" ID "}"
#define HDR "{\"camera_angle_x\":0.8,\"frames\":[" F0
    struct {
        const char *text, *needle, *what;
        int downscale;
    } cases[] = {
        {"", "transforms_train.json", "empty json", 1},
        {"{\"camera_angle_x\":0.8,\"frames\":[", "transforms_train.json", "malformed json", 1},
        {"{\"camera_angle_x\":0.8,\"frames\":[" F0 "]", "transforms_train.json",
         "unterminated object", 1},
        {"{\"camera_angle_x\":0.8,\"frames\":[" F0 "]}}", "transforms_train.json",
         "trailing garbage", 1},
        {"[1,2,3]", "transforms_train.json", "json array", 1},
        {"{\"camera_angle_x\":0.8}", "transforms_train.json", "missing frames", 1},
        {"{\"camera_angle_x\":0.8,\"frames\":{}}", "transforms_train.json", "frames not array", 1},
        {"{\"camera_angle_x\":0.8,\"frames\":[]}", "transforms_train.json", "empty frames", 1},
        {"{\"frames\":[" F0 "]}", "transforms_train.json", "missing camera_angle_x", 1},
        {"{\"camera_angle_x\":\"0.8\",\"frames\":[" F0 "]}", "transforms_train.json",
         "string camera_angle_x", 1},
        {"{\"camera_angle_x\":-0.8,\"frames\":[" F0 "]}", "transforms_train.json",
         "negative camera_angle_x", 1},
        {"{\"camera_angle_x\":4,\"frames\":[" F0 "]}", "transforms_train.json",
         "camera_angle_x >= pi", 1},
        {"{\"camera_angle_x\":1e999,\"frames\":[" F0 "]}", "transforms_train.json",
         "infinite camera_angle_x", 1},
        {HDR ",{\"file_path\":\"./train/r_9\",\"transform_matrix\":" ID "}]}", "train/r_9",
         "missing image", 1},
        {HDR ",{\"file_path\":\"./train/r_9.png\",\"transform_matrix\":" ID "}]}", "train/r_9.png",
         "missing image with extension", 1},
        {HDR ",{\"file_path\":\"./train/big\",\"transform_matrix\":" ID "}]}", "train/big.png",
         "different image size", 1},
        {HDR ",{\"file_path\":\"./train/corrupt\",\"transform_matrix\":" ID "}]}",
         "train/corrupt.png", "corrupt image", 1},
        {"{\"camera_angle_x\":0.8,\"frames\":[{\"file_path\":\"./train/corrupt\","
         "\"transform_matrix\":" ID "}," F0 "]}",
         "train/corrupt.png", "corrupt first image", 1},
        {HDR ",{\"file_path\":\"./train/r_1\",\"transform_matrix\":"
             "[[1e999,0,0,0],[0,1,0,0],[0,0,1,4],[0,0,0,1]]}]}",
         "transforms_train.json", "infinite matrix entry", 1},
        {HDR ",{\"file_path\":\"./train/r_1\",\"transform_matrix\":"
             "[[1,0,0,0],[0,1,0,0],[0,0,1,-1e999],[0,0,0,1]]}]}",
         "transforms_train.json", "infinite translation", 1},
        {HDR ",{\"file_path\":\"./train/r_1\",\"transform_matrix\":"
             "[[\"NaN\",0,0,0],[0,1,0,0],[0,0,1,4],[0,0,0,1]]}]}",
         "transforms_train.json", "string matrix entry", 1},
        {HDR ",{\"file_path\":\"./train/r_1\",\"transform_matrix\":"
             "[[null,0,0,0],[0,1,0,0],[0,0,1,4],[0,0,0,1]]}]}",
         "transforms_train.json", "null matrix entry", 1},
        {HDR ",{\"file_path\":\"./train/r_1\",\"transform_matrix\":"
             "[[2,0,0,0],[0,2,0,0],[0,0,2,4],[0,0,0,1]]}]}",
         "transforms_train.json", "scaled matrix", 1},
        {HDR ",{\"file_path\":\"./train/r_1\",\"transform_matrix\":"
             "[[1,0.5,0,0],[0,1,0,0],[0,0,1,4],[0,0,0,1]]}]}",
         "transforms_train.json", "sheared matrix", 1},
        {HDR ",{\"file_path\":\"./train/r_1\",\"transform_matrix\":"
             "[[1,0,0,0],[0,1,0,0],[0,0,-1,4],[0,0,0,1]]}]}",
         "transforms_train.json", "reflection", 1},
        {HDR ",{\"file_path\":\"./train/r_1\",\"transform_matrix\":"
             "[[1,0,0,0],[0,1,0,0],[0,0,1,4]]}]}",
         "transforms_train.json", "3x4 matrix", 1},
        {HDR ",{\"file_path\":\"./train/r_1\",\"transform_matrix\":"
             "[[1,0,0],[0,1,0],[0,0,1],[0,0,0]]}]}",
         "transforms_train.json", "4x3 matrix", 1},
        {HDR ",{\"file_path\":\"./train/r_1\",\"transform_matrix\":"
             "[[1,0,0,0],[0,1,0,0],[0,0,1,4],[0,0,1,1]]}]}",
         "transforms_train.json", "bad last row", 1},
        {HDR ",{\"file_path\":\"./train/r_1\"}]}", "transforms_train.json",
         "missing transform_matrix", 1},
        {HDR ",{\"transform_matrix\":" ID "}]}", "transforms_train.json", "missing file_path", 1},
        {HDR ",{\"file_path\":\"\",\"transform_matrix\":" ID "}]}", "transforms_train.json",
         "empty file_path", 1},
        {HDR ",{\"file_path\":7,\"transform_matrix\":" ID "}]}", "transforms_train.json",
         "numeric file_path", 1},
        {HDR ",42]}", "transforms_train.json", "frame not an object", 1},
        {HDR "]}", "transforms_train.json", "downscale 3 does not divide 4x4", 3},
        {HDR "]}", "--downscale", "downscale 0", 0},
        {HDR "]}", "--downscale", "downscale 65", 65},
    };
#undef HDR
#undef F0
#undef ID
    for (size_t i = 0; i < sizeof cases / sizeof *cases; i++) {
        write_json(dir, "transforms_train.json", cases[i].text);
        expect_load_error(dir, cases[i].downscale, cases[i].needle, cases[i].what);
    }
    /* sanity: the good two-frame dataset in the same folder loads */
    write_json(dir, "transforms_train.json",
               "{\"camera_angle_x\":0.8,\"frames\":["
               "{\"file_path\":\"./train/r_0\",\"transform_matrix\":"
               "[[1,0,0,0],[0,1,0,0],[0,0,1,4],[0,0,0,1]]},"
               "{\"file_path\":\"./train/r_1\",\"transform_matrix\":"
               "[[0,-1,0,0],[1,0,0,0],[0,0,1,4],[0,0,0,1]]}]}");
    nrf_load_opts o;
    nrf_load_opts_default(&o);
    o.holdout_every = 0;
    nrf_dataset ds;
    assert_int_equal(nrf_dataset_load_blender(&ds, dir, &o), NRF_OK);
    assert_int_equal(ds.n, 2);
    assert_int_equal(ds.has_alpha, 1); /* alpha 200 */
    nrf_dataset_free(&ds);
    o.holdout_every = 8; /* no val or test file: frame 0 is held out */
    assert_int_equal(nrf_dataset_load_blender(&ds, dir, &o), NRF_OK);
    assert_int_equal(ds.n, 1);
    assert_float_equal(ds.cams[0].c2w[0], 0.0, 0); /* frame 1 */
    nrf_dataset_free(&ds);
    /* far <= near */
    o.near = 5;
    o.far = 3;
    assert_int_not_equal(nrf_dataset_load_blender(&ds, dir, &o), NRF_OK);
    assert_null(ds.cams);
    /* a split that is not there (the data has a test split, so nothing is held out) */
    char test_json[4400];
    snprintf(test_json, sizeof test_json, "%s/transforms_test.json", dir);
    write_json(dir, "transforms_test.json", "{}");
    nrf_load_opts_default(&o);
    o.split = "val";
    assert_int_not_equal(nrf_dataset_load_blender(&ds, dir, &o), NRF_OK);
    assert_non_null(strstr(nrf_last_error(), "transforms_val.json"));
    remove(test_json);
    /* an unreadable image (a directory where the image should be) */
    snprintf(path, sizeof path, "%s/r_dir.png", sub);
    mkdir_p(path);
    write_json(dir, "transforms_train.json",
               "{\"camera_angle_x\":0.8,\"frames\":[{\"file_path\":\"./train/r_0\","
               "\"transform_matrix\":[[1,0,0,0],[0,1,0,0],[0,0,1,4],[0,0,0,1]]},"
               "{\"file_path\":\"./train/r_dir.png\",\"transform_matrix\":"
               "[[1,0,0,0],[0,1,0,0],[0,0,1,4],[0,0,0,1]]}]}");
    expect_load_error(dir, 1, "train/r_dir.png", "image is a directory");
}

/* A Blender-style dataset with only transforms_train.json (no val or test file) holds out every
 * Nth view (--holdout-every, default 8) for val and test, as a single transforms.json does. */
static void test_blender_train_only_holdout(void **state) {
    (void)state;
    char dir[4200], sub[4300], path[4400];
    tpath(dir, sizeof dir, "trainonly");
    snprintf(sub, sizeof sub, "%s/train", dir);
    mkdir_p(dir);
    mkdir_p(sub);
    uint8_t px[4 * 4 * 4];
    memset(px, 200, sizeof px);
    snprintf(path, sizeof path, "%s/r.png", sub);
    write_png8(path, 4, 4, 4, px);
    /* 11 frames; frame i sits at x = i */
    char json[8192];
    size_t len = (size_t)snprintf(json, sizeof json, "{\"camera_angle_x\":0.8,\"frames\":[");
    for (int i = 0; i < 11; i++)
        len += (size_t)snprintf(json + len, sizeof json - len,
                                "%s{\"file_path\":\"./train/r\",\"transform_matrix\":"
                                "[[1,0,0,%d],[0,1,0,0],[0,0,1,4],[0,0,0,1]]}",
                                i ? "," : "", i);
    snprintf(json + len, sizeof json - len, "]}");
    write_json(dir, "transforms_train.json", json);
    struct {
        const char *split;
        int every, n, first, second;
    } cases[] = {{"train", 8, 9, 1, 2}, {"test", 8, 2, 0, 8}, {"val", 8, 2, 0, 8},
                 {"all", 8, 11, 0, 1},  {"test", 5, 3, 0, 5}, {"train", 0, 11, 0, 1}};
    for (size_t c = 0; c < sizeof cases / sizeof *cases; c++) {
        nrf_load_opts o;
        nrf_load_opts_default(&o);
        o.split = cases[c].split;
        o.holdout_every = cases[c].every;
        nrf_dataset ds;
        nrf_status s = nrf_dataset_load(&ds, dir, &o); /* format detection: blender */
        if (s != NRF_OK) fail_msg("%s every %d: %s", o.split, o.holdout_every, nrf_last_error());
        assert_int_equal(ds.n, cases[c].n);
        assert_float_equal(ds.cams[0].c2w[3], cases[c].first, 0);
        assert_float_equal(ds.cams[1].c2w[3], cases[c].second, 0);
        nrf_dataset_free(&ds);
    }
    /* --limit counts the views of the split */
    nrf_load_opts o;
    nrf_load_opts_default(&o);
    o.split = "test";
    o.limit = 1;
    nrf_dataset ds;
    assert_int_equal(nrf_dataset_load(&ds, dir, &o), NRF_OK);
    assert_int_equal(ds.n, 1);
    assert_float_equal(ds.cams[0].c2w[3], 0, 0);
    nrf_dataset_free(&ds);
    /* no held-out views: a clear error, nothing allocated */
    o.limit = 0;
    o.holdout_every = 0;
    memset(&ds, 0x5A, sizeof ds);
    assert_int_not_equal(nrf_dataset_load(&ds, dir, &o), NRF_OK);
    assert_non_null(strstr(nrf_last_error(), "no test views"));
    assert_null(ds.cams);
}

/* ----------------------------------------------------------------------------------- rays */

static void test_camera_rays(void **state) {
    (void)state;
    static const double ax[3] = {0.48, 0.6, 0.64}, t[3] = {1, -2, 3};
    double m[16];
    rigid(m, ax, 0.9, t);
    assert_int_equal(nrf_check_rigid(m, 1e-6), NRF_OK);
    nrf_camera cam;
    memset(&cam, 0, sizeof cam);
    for (int i = 0; i < 12; i++) cam.c2w[i] = (float)m[i];
    cam.w = 7, cam.h = 5;
    cam.fx = 10, cam.fy = 12;
    cam.cx = 3.5f, cam.cy = 2.5f;
    float o[3], d[3];
    /* centre pixel (3, 2): along the camera's -z axis (minus the third rotation column) */
    nrf_camera_ray(&cam, 3 + 0.5f, 2 + 0.5f, o, d);
    for (int r = 0; r < 3; r++) {
        assert_true(fabs(o[r] - t[r]) < 1e-6);
        assert_true(fabs(d[r] + m[r * 4 + 2]) < 1e-6);
    }
    /* corner pixel (0, 0) and (6, 4): the pinhole formula */
    int px[2][2] = {{0, 0}, {6, 4}};
    for (int k = 0; k < 2; k++) {
        double x = (px[k][0] + 0.5 - cam.cx) / cam.fx, y = -(px[k][1] + 0.5 - cam.cy) / cam.fy,
               z = -1;
        double w[3], n = 0;
        for (int r = 0; r < 3; r++) {
            w[r] = m[r * 4 + 0] * x + m[r * 4 + 1] * y + m[r * 4 + 2] * z;
            n += w[r] * w[r];
        }
        n = sqrt(n);
        nrf_camera_ray(&cam, px[k][0] + 0.5f, px[k][1] + 0.5f, o, d);
        double dn = 0;
        for (int r = 0; r < 3; r++) {
            if (fabs(d[r] - w[r] / n) > 1e-6)
                fail_msg("pixel (%d,%d) dir[%d] = %g, expected %g", px[k][0], px[k][1], r, d[r],
                         w[r] / n);
            dn += (double)d[r] * d[r];
        }
        assert_true(fabs(dn - 1) < 1e-6);
    }
    /* top-left corner goes left (-x) and up (+y) in camera space */
    nrf_camera_ray(&cam, 0.5f, 0.5f, o, d);
    double cx = 0, cy = 0;
    for (int r = 0; r < 3; r++) cx += d[r] * m[r * 4 + 0], cy += d[r] * m[r * 4 + 1];
    assert_true(cx < 0 && cy > 0);

    /* identity look-down-z camera: direction is exactly (0, 0, -1) at the centre */
    memset(cam.c2w, 0, sizeof cam.c2w);
    cam.c2w[0] = cam.c2w[5] = cam.c2w[10] = 1;
    nrf_camera_ray(&cam, 3.5f, 2.5f, o, d);
    assert_true(d[0] == 0 && d[1] == 0 && d[2] == -1);

    /* nrf_check_rigid itself */
    double bad[16];
    memcpy(bad, m, sizeof bad);
    bad[5] *= 2;
    assert_int_equal(nrf_check_rigid(bad, 1e-3), NRF_ERR_FORMAT);
    memcpy(bad, m, sizeof bad);
    for (int r = 0; r < 3; r++) bad[r * 4 + 2] = -bad[r * 4 + 2];
    assert_int_equal(nrf_check_rigid(bad, 1e-3), NRF_ERR_FORMAT);
    assert_non_null(strstr(nrf_last_error(), "reflection"));
    memcpy(bad, m, sizeof bad);
    bad[3] = NAN;
    assert_int_equal(nrf_check_rigid(bad, 1e-3), NRF_ERR_FORMAT);
}

/* ------------------------------------------------------------------------------ real data */

static void test_lego(void **state) {
    (void)state;
    const char *shared = getenv("NRF_SHARED_DATA");
    char dir[4200], json[4300];
    snprintf(dir, sizeof dir, "%s/lego_400", shared && *shared ? shared : "../shared/data");
    snprintf(json, sizeof json, "%s/transforms_test.json", dir);
    FILE *f = fopen(json, "rb");
    if (!f) NRF_SKIP("lego: %s not found (set NRF_SHARED_DATA to the folder of lego_400)", json);
    fclose(f);
    nrf_load_opts o;
    nrf_load_opts_default(&o);
    o.split = "test";
    o.limit = 2;
    o.downscale = 4;
    nrf_dataset ds;
    nrf_status s = nrf_dataset_load_blender(&ds, dir, &o);
    if (s != NRF_OK) fail_msg("%s", nrf_last_error());
    assert_int_equal(ds.n, 2);
    double focal = 0.5 * 400 / tan(0.5 * 0.6911112070083618) / 4;
    for (int k = 0; k < 2; k++) {
        assert_int_equal(ds.cams[k].w, 100);
        assert_int_equal(ds.cams[k].h, 100);
        assert_true(fabs(ds.cams[k].fx - focal) < 1e-4);
        assert_true(ds.cams[k].cx == 50.0f && ds.cams[k].cy == 50.0f);
        double r[16];
        for (int i = 0; i < 12; i++) r[i] = ds.cams[k].c2w[i];
        r[12] = r[13] = r[14] = 0, r[15] = 1;
        assert_int_equal(nrf_check_rigid(r, 1e-4), NRF_OK);
    }
    assert_int_equal(ds.has_alpha, 1);
    assert_string_equal(ds.name, "test");
    nrf_dataset_free(&ds);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_png_8bit),
        cmocka_unit_test(test_png_16bit),
        cmocka_unit_test(test_png_palette_and_low_depth),
        cmocka_unit_test(test_jpeg),
        cmocka_unit_test(test_write_png_round_trip),
        cmocka_unit_test(test_corrupt_images),
        cmocka_unit_test(test_png_size_limits),
        cmocka_unit_test(test_blender_round_trip),
        cmocka_unit_test(test_blender_bad_inputs),
        cmocka_unit_test(test_blender_train_only_holdout),
        cmocka_unit_test(test_camera_rays),
        cmocka_unit_test(test_lego),
    };
    return nrf_run_tests(tests, setup_dir, teardown_dir);
}
