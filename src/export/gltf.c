/* glTF 2.0 writer: .glb and .gltf + .bin + .png. */
#include "export/gltf.h"

#include "core/fs.h"
#include "io/image.h"

#include <cjson/cJSON.h>
#include <math.h>
#include <png.h>
#include <setjmp.h>
#include <stdlib.h>
#include <string.h>

/* ---- PNG in memory ---- */

typedef struct {
    uint8_t *p;
    size_t n, cap;
    int oom;
} membuf;

static void mem_write(png_structp png, png_bytep data, png_size_t len) {
    membuf *b = png_get_io_ptr(png);
    if (b->oom) return;
    if (b->n + len > b->cap) {
        size_t c = b->cap ? b->cap : 1 << 16;
        while (c < b->n + len) c *= 2;
        uint8_t *q = realloc(b->p, c);
        if (!q) {
            b->oom = 1;
            return;
        }
        b->p = q, b->cap = c;
    }
    memcpy(b->p + b->n, data, len);
    b->n += len;
}

static void mem_flush(png_structp png) {
    (void)png;
}

nrf_status nrf_png_encode(const uint8_t *pixels, int w, int h, int c, uint8_t **out, size_t *n) {
    *out = NULL;
    *n = 0;
    if (w <= 0 || h <= 0 || (c != 3 && c != 4))
        return nrf_fail(NRF_ERR_ARG, "PNG: %dx%d with %d channels", w, h, c);
    png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, NULL, NULL, NULL);
    png_infop info = png ? png_create_info_struct(png) : NULL;
    png_bytep *rows = malloc(sizeof(png_bytep) * (size_t)h);
    membuf b = {0};
    if (!png || !info || !rows) {
        png_destroy_write_struct(&png, info ? &info : NULL);
        free(rows);
        return nrf_fail(NRF_ERR_NOMEM, "PNG: out of memory");
    }
    if (setjmp(png_jmpbuf(png))) {
        png_destroy_write_struct(&png, &info);
        free(rows);
        free(b.p);
        return nrf_fail(NRF_ERR_NOMEM, "PNG: encoding failed");
    }
    png_set_write_fn(png, &b, mem_write, mem_flush);
    png_set_IHDR(png, info, (png_uint_32)w, (png_uint_32)h, 8,
                 c == 4 ? PNG_COLOR_TYPE_RGB_ALPHA : PNG_COLOR_TYPE_RGB, PNG_INTERLACE_NONE,
                 PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
    png_set_sRGB(png, info, PNG_sRGB_INTENT_PERCEPTUAL);
    png_write_info(png, info);
    for (int y = 0; y < h; y++) rows[y] = (png_bytep)(pixels + (size_t)y * w * c);
    png_write_image(png, rows);
    png_write_end(png, info);
    png_destroy_write_struct(&png, &info);
    free(rows);
    if (b.oom) {
        free(b.p);
        return nrf_fail(NRF_ERR_NOMEM, "PNG: out of memory");
    }
    *out = b.p;
    *n = b.n;
    return NRF_OK;
}

/* ---- axes ---- */

void nrf_gltf_axes(const float *up, float rot[9]) {
    /* A: the smallest rotation taking u to +z (Rodrigues about u x z) */
    float u[3] = {0, 0, 1};
    if (up) {
        float l = sqrtf(up[0] * up[0] + up[1] * up[1] + up[2] * up[2]);
        if (l > 0 && isfinite(l)) u[0] = up[0] / l, u[1] = up[1] / l, u[2] = up[2] / l;
    }
    float A[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
    float ax[3] = {u[1], -u[0], 0}; /* u x z */
    float s = sqrtf(ax[0] * ax[0] + ax[1] * ax[1]), c = u[2];
    if (s > 1e-7f) {
        float k[3] = {ax[0] / s, ax[1] / s, 0};
        float K[9] = {0, -k[2], k[1], k[2], 0, -k[0], -k[1], k[0], 0};
        float K2[9];
        for (int i = 0; i < 3; i++)
            for (int j = 0; j < 3; j++) {
                K2[3 * i + j] = 0;
                for (int q = 0; q < 3; q++) K2[3 * i + j] += K[3 * i + q] * K[3 * q + j];
            }
        for (int i = 0; i < 9; i++) A[i] += s * K[i] + (1 - c) * K2[i];
    } else if (c < 0) {
        A[4] = -1, A[8] = -1; /* upside down: half a turn about x */
    }
    /* B: z up -> y up, (x, y, z) -> (x, z, -y) */
    static const float B[9] = {1, 0, 0, 0, 0, 1, 0, -1, 0};
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) {
            rot[3 * i + j] = 0;
            for (int q = 0; q < 3; q++) rot[3 * i + j] += B[3 * i + q] * A[3 * q + j];
        }
}

/* ---- the document ---- */

static size_t pad4(size_t n) {
    return (n + 3) & ~(size_t)3;
}

/* percent-encodes a file name for a URI (RFC 3986 unreserved characters kept) */
static void uri_encode(const char *s, char *out, size_t cap) {
    static const char hex[] = "0123456789ABCDEF";
    size_t j = 0;
    for (; *s && j + 4 < cap; s++) {
        unsigned char ch = (unsigned char)*s;
        if ((ch >= 'A' && ch <= 'Z') || (ch >= 'a' && ch <= 'z') || (ch >= '0' && ch <= '9') ||
            ch == '-' || ch == '_' || ch == '.' || ch == '~') {
            out[j++] = (char)ch;
        } else {
            out[j++] = '%';
            out[j++] = hex[ch >> 4];
            out[j++] = hex[ch & 15];
        }
    }
    out[j] = 0;
}

static const char *base_name(const char *path) {
    const char *s = strrchr(path, '/');
    return s ? s + 1 : path;
}

static cJSON *view_json(size_t off, size_t len, int target) {
    cJSON *v = cJSON_CreateObject();
    cJSON_AddNumberToObject(v, "buffer", 0);
    cJSON_AddNumberToObject(v, "byteOffset", (double)off);
    cJSON_AddNumberToObject(v, "byteLength", (double)len);
    if (target) cJSON_AddNumberToObject(v, "target", target);
    return v;
}

static cJSON *accessor_json(int view, int ctype, size_t count, const char *type) {
    cJSON *a = cJSON_CreateObject();
    cJSON_AddNumberToObject(a, "bufferView", view);
    cJSON_AddNumberToObject(a, "componentType", ctype);
    cJSON_AddNumberToObject(a, "count", (double)count);
    cJSON_AddStringToObject(a, "type", type);
    return a;
}

static cJSON *vec_json(const float *v, int n) {
    cJSON *a = cJSON_CreateArray();
    for (int i = 0; i < n; i++) cJSON_AddItemToArray(a, cJSON_CreateNumber(v[i]));
    return a;
}

static float srgb_to_linear(float c) {
    return c <= 0.04045f ? c / 12.92f : powf((c + 0.055f) / 1.055f, 2.4f);
}

nrf_status nrf_mesh_write_gltf(const nrf_mesh *m, const char *path, int binary, const float *up) {
    int textured = m->uv && m->tex && m->tex_w > 0 && m->tex_h > 0;
    int colored = !textured && m->rgb;
    size_t nv = (size_t)m->n_verts, ni = m->tri ? 3 * (size_t)m->n_tris : 0;
    if (nv == 0) return nrf_fail(NRF_ERR_ARG, "%s: a glTF mesh needs vertices", path);
    float rot[9];
    nrf_gltf_axes(up, rot);
    /* the buffer: positions, normals, uvs or colours, indices, [png] */
    size_t off_pos = 0, len_pos = 12 * nv;
    size_t off_nrm = off_pos + len_pos, len_nrm = m->normal ? 12 * nv : 0;
    size_t off_att = off_nrm + len_nrm, len_att = textured ? 8 * nv : colored ? 12 * nv : 0;
    size_t off_idx = off_att + len_att, len_idx = 4 * ni;
    size_t off_png = off_idx + len_idx;
    uint8_t *png = NULL;
    size_t png_n = 0;
    nrf_status st = NRF_OK;
    if (textured) NRF_TRY(nrf_png_encode(m->tex, m->tex_w, m->tex_h, 3, &png, &png_n));
    size_t bin_n = binary ? pad4(off_png + png_n) : off_png;
    uint8_t *bin = calloc(bin_n ? bin_n : 1, 1);
    char *json = NULL;
    cJSON *root = NULL;
    if (!bin) {
        free(png);
        return nrf_fail(NRF_ERR_NOMEM, "%s: out of memory for a %zu-byte buffer", path, bin_n);
    }
    float lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
    float *P = (float *)(bin + off_pos), *N = (float *)(bin + off_nrm);
    for (size_t v = 0; v < nv; v++) {
        const float *p = m->pos + 3 * v;
        for (int i = 0; i < 3; i++) {
            float x = rot[3 * i] * p[0] + rot[3 * i + 1] * p[1] + rot[3 * i + 2] * p[2];
            P[3 * v + i] = x;
            lo[i] = fminf(lo[i], x), hi[i] = fmaxf(hi[i], x);
        }
        if (m->normal) {
            const float *n = m->normal + 3 * v;
            float q[3];
            for (int i = 0; i < 3; i++)
                q[i] = rot[3 * i] * n[0] + rot[3 * i + 1] * n[1] + rot[3 * i + 2] * n[2];
            float l = sqrtf(q[0] * q[0] + q[1] * q[1] + q[2] * q[2]);
            if (!(l > 0) || !isfinite(l)) q[0] = q[2] = 0, q[1] = 1, l = 1;
            for (int i = 0; i < 3; i++) N[3 * v + i] = q[i] / l;
        }
    }
    if (textured) memcpy(bin + off_att, m->uv, 8 * nv);
    if (colored) {
        float *C = (float *)(bin + off_att);
        for (size_t i = 0; i < 3 * nv; i++) C[i] = srgb_to_linear(m->rgb[i] / 255.0f);
    }
    if (ni) {
        uint32_t *I = (uint32_t *)(bin + off_idx);
        for (size_t i = 0; i < ni; i++) I[i] = (uint32_t)m->tri[i];
    }
    if (binary && png) memcpy(bin + off_png, png, png_n);

    char bin_path[4200], png_path[4200], uri[4200];
    if (!binary) {
        if ((st = nrf_path_with_ext(path, ".bin", bin_path, sizeof bin_path)) != NRF_OK ||
            (st = nrf_path_with_ext(path, ".png", png_path, sizeof png_path)) != NRF_OK)
            goto done;
    }
    root = cJSON_CreateObject();
    cJSON *asset = cJSON_AddObjectToObject(root, "asset");
    cJSON_AddStringToObject(asset, "version", "2.0");
    cJSON_AddStringToObject(asset, "generator", "nerfc export mesh");
    cJSON_AddNumberToObject(root, "scene", 0);
    cJSON *scene = cJSON_CreateObject();
    cJSON *nodes_ref = cJSON_AddArrayToObject(scene, "nodes");
    cJSON_AddItemToArray(nodes_ref, cJSON_CreateNumber(0));
    cJSON_AddItemToArray(cJSON_AddArrayToObject(root, "scenes"), scene);
    cJSON *node = cJSON_CreateObject();
    cJSON_AddStringToObject(node, "name", "nerfc mesh");
    cJSON_AddNumberToObject(node, "mesh", 0);
    cJSON_AddItemToArray(cJSON_AddArrayToObject(root, "nodes"), node);

    cJSON *views = cJSON_AddArrayToObject(root, "bufferViews");
    cJSON *accs = cJSON_AddArrayToObject(root, "accessors");
    cJSON *prim = cJSON_CreateObject();
    cJSON *attr = cJSON_AddObjectToObject(prim, "attributes");
    int nview = 0, nacc = 0;
    cJSON_AddItemToArray(views, view_json(off_pos, len_pos, 34962));
    cJSON *a = accessor_json(nview++, 5126, nv, "VEC3");
    cJSON_AddItemToObject(a, "min", vec_json(lo, 3));
    cJSON_AddItemToObject(a, "max", vec_json(hi, 3));
    cJSON_AddItemToArray(accs, a);
    cJSON_AddNumberToObject(attr, "POSITION", nacc++);
    if (m->normal) {
        cJSON_AddItemToArray(views, view_json(off_nrm, len_nrm, 34962));
        cJSON_AddItemToArray(accs, accessor_json(nview++, 5126, nv, "VEC3"));
        cJSON_AddNumberToObject(attr, "NORMAL", nacc++);
    }
    if (textured || colored) {
        cJSON_AddItemToArray(views, view_json(off_att, len_att, 34962));
        cJSON_AddItemToArray(accs, accessor_json(nview++, 5126, nv, textured ? "VEC2" : "VEC3"));
        cJSON_AddNumberToObject(attr, textured ? "TEXCOORD_0" : "COLOR_0", nacc++);
    }
    if (ni) {
        cJSON_AddItemToArray(views, view_json(off_idx, len_idx, 34963));
        cJSON_AddItemToArray(accs, accessor_json(nview++, 5125, ni, "SCALAR"));
        cJSON_AddNumberToObject(prim, "indices", nacc++);
    }
    cJSON_AddNumberToObject(prim, "material", 0);
    cJSON_AddNumberToObject(prim, "mode", ni ? 4 : 0);
    cJSON *mesh = cJSON_CreateObject();
    cJSON_AddStringToObject(mesh, "name", "nerfc mesh");
    cJSON_AddItemToArray(cJSON_AddArrayToObject(mesh, "primitives"), prim);
    cJSON_AddItemToArray(cJSON_AddArrayToObject(root, "meshes"), mesh);

    cJSON *mat = cJSON_CreateObject();
    cJSON_AddStringToObject(mat, "name", "nerfc field colour");
    cJSON *pbr = cJSON_AddObjectToObject(mat, "pbrMetallicRoughness");
    if (textured) {
        cJSON *bt = cJSON_AddObjectToObject(pbr, "baseColorTexture");
        cJSON_AddNumberToObject(bt, "index", 0);
    }
    cJSON_AddNumberToObject(pbr, "metallicFactor", 0);
    cJSON_AddNumberToObject(pbr, "roughnessFactor", 1);
    cJSON_AddBoolToObject(mat, "doubleSided", 1);
    cJSON_AddObjectToObject(cJSON_AddObjectToObject(mat, "extensions"), "KHR_materials_unlit");
    cJSON_AddItemToArray(cJSON_AddArrayToObject(root, "materials"), mat);
    cJSON_AddItemToArray(cJSON_AddArrayToObject(root, "extensionsUsed"),
                         cJSON_CreateString("KHR_materials_unlit"));
    if (textured) {
        cJSON *smp = cJSON_CreateObject();
        cJSON_AddNumberToObject(smp, "magFilter", 9729); /* LINEAR */
        cJSON_AddNumberToObject(smp, "minFilter", 9987); /* LINEAR_MIPMAP_LINEAR */
        cJSON_AddNumberToObject(smp, "wrapS", 33071);    /* CLAMP_TO_EDGE */
        cJSON_AddNumberToObject(smp, "wrapT", 33071);
        cJSON_AddItemToArray(cJSON_AddArrayToObject(root, "samplers"), smp);
        cJSON *tex = cJSON_CreateObject();
        cJSON_AddNumberToObject(tex, "sampler", 0);
        cJSON_AddNumberToObject(tex, "source", 0);
        cJSON_AddItemToArray(cJSON_AddArrayToObject(root, "textures"), tex);
        cJSON *img = cJSON_CreateObject();
        if (binary) {
            cJSON_AddItemToArray(views, view_json(off_png, png_n, 0));
            cJSON_AddNumberToObject(img, "bufferView", nview++);
            cJSON_AddStringToObject(img, "mimeType", "image/png");
        } else {
            uri_encode(base_name(png_path), uri, sizeof uri);
            cJSON_AddStringToObject(img, "uri", uri);
        }
        cJSON_AddItemToArray(cJSON_AddArrayToObject(root, "images"), img);
    }
    cJSON *buf = cJSON_CreateObject();
    cJSON_AddNumberToObject(buf, "byteLength", (double)bin_n);
    if (!binary) {
        uri_encode(base_name(bin_path), uri, sizeof uri);
        cJSON_AddStringToObject(buf, "uri", uri);
    }
    cJSON_AddItemToArray(cJSON_AddArrayToObject(root, "buffers"), buf);
    json = cJSON_PrintUnformatted(root);
    if (!json) {
        st = nrf_fail(NRF_ERR_NOMEM, "%s: out of memory for the glTF document", path);
        goto done;
    }
    if (!binary) {
        /* the files the document names first, the document last */
        if (textured && (st = nrf_write_file_atomic(png_path, png, png_n)) != NRF_OK) goto done;
        if ((st = nrf_write_file_atomic(bin_path, bin, bin_n)) != NRF_OK) goto done;
        st = nrf_write_file_atomic(path, json, strlen(json));
        goto done;
    }
    {
        size_t jn = strlen(json), jpad = pad4(jn);
        size_t total = 12 + 8 + jpad + 8 + bin_n;
        if (total > UINT32_MAX) {
            st = nrf_fail(NRF_ERR_LIMIT, "%s: %zu bytes, over the 4 GiB of a .glb", path, total);
            goto done;
        }
        uint8_t *glb = malloc(total);
        if (!glb) {
            st = nrf_fail(NRF_ERR_NOMEM, "%s: out of memory", path);
            goto done;
        }
        uint32_t hdr[5] = {0x46546C67u, 2u, (uint32_t)total, (uint32_t)jpad, 0x4E4F534Au};
        memcpy(glb, hdr, 20);
        memcpy(glb + 20, json, jn);
        memset(glb + 20 + jn, ' ', jpad - jn);
        uint32_t bh[2] = {(uint32_t)bin_n, 0x004E4942u};
        memcpy(glb + 20 + jpad, bh, 8);
        memcpy(glb + 28 + jpad, bin, bin_n);
        st = nrf_write_file_atomic(path, glb, total);
        free(glb);
    }
done:
    cJSON_free(json);
    cJSON_Delete(root);
    free(bin);
    free(png);
    return st;
}
