/* PLY point clouds (scene/ply.h). */
#include "scene/ply.h"

#include "core/fs.h"
#include "core/limits.h"

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define PLY_MAX_PROPS 64

static int type_size(const char *t) {
    static const struct {
        const char *name;
        int size;
    } types[] = {{"char", 1},  {"uchar", 1},   {"int8", 1},   {"uint8", 1},
                 {"short", 2}, {"ushort", 2},  {"int16", 2},  {"uint16", 2},
                 {"int", 4},   {"uint", 4},    {"int32", 4},  {"uint32", 4},
                 {"float", 4}, {"float32", 4}, {"double", 8}, {"float64", 8}};
    for (size_t i = 0; i < sizeof types / sizeof *types; i++)
        if (!strcmp(t, types[i].name)) return types[i].size;
    return 0;
}

/* A binary little-endian value of PLY type t at p, as a double. */
static double get_value(const char *t, const uint8_t *p) {
    uint64_t u = 0;
    int n = type_size(t);
    for (int i = 0; i < n; i++) u |= (uint64_t)p[i] << (8 * i);
    if (!strcmp(t, "float") || !strcmp(t, "float32")) {
        uint32_t w = (uint32_t)u;
        float f;
        memcpy(&f, &w, 4);
        return f;
    }
    if (!strcmp(t, "double") || !strcmp(t, "float64")) {
        double d;
        memcpy(&d, &u, 8);
        return d;
    }
    int is_signed = t[0] != 'u';
    if (is_signed && n < 8 && (u >> (8 * n - 1)) & 1)
        return (double)((int64_t)u - ((int64_t)1 << (8 * n)));
    return (double)u;
}

nrf_status nrf_ply_read_points(const char *path, float **xyz, size_t *n_out) {
    *xyz = NULL;
    *n_out = 0;
    char *text = NULL;
    size_t len = 0;
    size_t cap = (size_t)nrf_limit.points * 64 + (1u << 20);
    if (cap > ((size_t)1 << 34)) cap = (size_t)1 << 34;
    NRF_TRY(nrf_read_file(path, cap, &text, &len));
    nrf_status s = NRF_OK;
    char types[PLY_MAX_PROPS][16];
    int n_props = 0, ix = -1, iy = -1, iz = -1, ascii = -1, in_vertex = 0, seen_vertex = 0;
    long long nv = -1;
    size_t pos = 0, line_no = 0;
    if (len < 4 || memcmp(text, "ply", 3) || (text[3] != '\n' && text[3] != '\r')) {
        free(text);
        return nrf_fail(NRF_ERR_FORMAT, "%s: not a PLY file (no 'ply' line)", path);
    }
    int ended = 0;
    while (pos < len && !ended && s == NRF_OK) {
        size_t e = pos;
        while (e < len && text[e] != '\n') e++;
        char line[256];
        size_t ll = e - pos < sizeof line - 1 ? e - pos : sizeof line - 1;
        memcpy(line, text + pos, ll);
        line[ll] = 0;
        if (ll && line[ll - 1] == '\r') line[--ll] = 0;
        pos = e < len ? e + 1 : e;
        line_no++;
        char a[64] = "", b[64] = "", c[64] = "";
        int k = sscanf(line, "%63s %63s %63s", a, b, c);
        if (k <= 0 || !strcmp(a, "comment") || !strcmp(a, "obj_info") || !strcmp(a, "ply"))
            continue;
        if (!strcmp(a, "end_header")) {
            ended = 1;
        } else if (!strcmp(a, "format")) {
            if (!strcmp(b, "ascii"))
                ascii = 1;
            else if (!strcmp(b, "binary_little_endian"))
                ascii = 0;
            else
                s = nrf_fail(NRF_ERR_FORMAT,
                             "%s: PLY format '%s' is not ascii or "
                             "binary_little_endian",
                             path, b);
        } else if (!strcmp(a, "element")) {
            in_vertex = !strcmp(b, "vertex");
            if (in_vertex) {
                if (seen_vertex) s = nrf_fail(NRF_ERR_FORMAT, "%s: two vertex elements", path);
                char *end;
                nv = strtoll(c, &end, 10);
                if (k < 3 || *end || nv < 0)
                    s = nrf_fail(NRF_ERR_FORMAT, "%s: header line %zu: bad vertex count", path,
                                 line_no);
                else if (nv > nrf_limit.points)
                    s = nrf_fail(NRF_ERR_LIMIT,
                                 "%s: %lld points, the limit is %lld (NERFC_MAX_POINTS)", path, nv,
                                 nrf_limit.points);
                seen_vertex = 1;
            } else if (!seen_vertex) {
                s = nrf_fail(NRF_ERR_FORMAT, "%s: the vertex element must come first", path);
            }
        } else if (!strcmp(a, "property")) {
            if (!in_vertex) continue;
            if (!strcmp(b, "list")) {
                s = nrf_fail(NRF_ERR_FORMAT, "%s: a list property in the vertex element", path);
            } else if (!type_size(b) || k < 3) {
                s = nrf_fail(NRF_ERR_FORMAT, "%s: header line %zu: unknown property type '%s'",
                             path, line_no, b);
            } else if (n_props >= PLY_MAX_PROPS) {
                s = nrf_fail(NRF_ERR_FORMAT, "%s: more than %d vertex properties", path,
                             PLY_MAX_PROPS);
            } else {
                snprintf(types[n_props], sizeof types[n_props], "%s", b);
                if (!strcmp(c, "x")) ix = n_props;
                if (!strcmp(c, "y")) iy = n_props;
                if (!strcmp(c, "z")) iz = n_props;
                n_props++;
            }
        } else {
            s = nrf_fail(NRF_ERR_FORMAT, "%s: header line %zu: unexpected '%s'", path, line_no, a);
        }
    }
    if (s == NRF_OK && !ended) s = nrf_fail(NRF_ERR_FORMAT, "%s: no end_header line", path);
    if (s == NRF_OK && ascii < 0) s = nrf_fail(NRF_ERR_FORMAT, "%s: no format line", path);
    if (s == NRF_OK && nv < 0) s = nrf_fail(NRF_ERR_FORMAT, "%s: no vertex element", path);
    if (s == NRF_OK && (ix < 0 || iy < 0 || iz < 0))
        s = nrf_fail(NRF_ERR_FORMAT, "%s: the vertices have no x, y and z", path);
    size_t rec = 0;
    for (int p = 0; p < n_props; p++) rec += (size_t)type_size(types[p]);
    if (s == NRF_OK && !ascii && (size_t)nv > (len - pos) / (rec ? rec : 1))
        s = nrf_fail(NRF_ERR_FORMAT, "%s: %lld vertices of %zu bytes but %zu bytes of data", path,
                     nv, rec, len - pos);
    float *out = NULL;
    if (s == NRF_OK && nv > 0) {
        out = malloc(sizeof(float) * 3 * (size_t)nv);
        if (!out) s = nrf_fail(NRF_ERR_NOMEM, "%s: out of memory for %lld points", path, nv);
    }
    for (long long v = 0; s == NRF_OK && v < nv; v++) {
        double val[3];
        if (!ascii) {
            const uint8_t *p = (const uint8_t *)text + pos + rec * (size_t)v;
            size_t off = 0;
            for (int q = 0; q < n_props; q++) {
                if (q == ix || q == iy || q == iz)
                    val[q == ix ? 0 : q == iy ? 1 : 2] = get_value(types[q], p + off);
                off += (size_t)type_size(types[q]);
            }
        } else {
            for (int q = 0; q < n_props && s == NRF_OK; q++) {
                while (pos < len && (text[pos] == ' ' || text[pos] == '\t' || text[pos] == '\n' ||
                                     text[pos] == '\r'))
                    pos++;
                if (pos >= len) {
                    s = nrf_fail(NRF_ERR_FORMAT, "%s: ends at vertex %lld of %lld", path, v, nv);
                    break;
                }
                char num[64];
                size_t m = 0;
                while (pos < len && m < sizeof num - 1 && text[pos] != ' ' && text[pos] != '\t' &&
                       text[pos] != '\n' && text[pos] != '\r')
                    num[m++] = text[pos++];
                num[m] = 0;
                char *end;
                double x = strtod(num, &end);
                if (end == num || *end)
                    s = nrf_fail(NRF_ERR_FORMAT, "%s: vertex %lld: '%s' is not a number", path, v,
                                 num);
                else if (q == ix || q == iy || q == iz)
                    val[q == ix ? 0 : q == iy ? 1 : 2] = x;
            }
            if (s != NRF_OK) break;
        }
        for (int k = 0; k < 3; k++)
            if (!isfinite(val[k]) || fabs(val[k]) > 1e30) {
                s = nrf_fail(NRF_ERR_FORMAT, "%s: vertex %lld is not finite", path, v);
                break;
            }
        if (s == NRF_OK)
            for (int k = 0; k < 3; k++) out[3 * v + k] = (float)val[k];
    }
    free(text);
    if (s != NRF_OK) {
        free(out);
        return s;
    }
    *xyz = out;
    *n_out = (size_t)nv;
    return NRF_OK;
}

nrf_status nrf_ply_write_points(const char *path, const float *xyz, size_t n) {
    char head[256];
    int hl = snprintf(head, sizeof head,
                      "ply\nformat binary_little_endian 1.0\ncomment written by nerfc\nelement "
                      "vertex %zu\nproperty float x\nproperty float y\nproperty float z\n"
                      "end_header\n",
                      n);
    size_t total = (size_t)hl + 12 * n;
    uint8_t *buf = malloc(total ? total : 1);
    if (!buf) return nrf_fail(NRF_ERR_NOMEM, "%s: out of memory", path);
    memcpy(buf, head, (size_t)hl);
    for (size_t i = 0; i < 3 * n; i++) {
        uint32_t w;
        memcpy(&w, xyz + i, 4);
        for (int b = 0; b < 4; b++) buf[hl + 4 * i + b] = (uint8_t)(w >> (8 * b));
    }
    nrf_status s = nrf_write_file_atomic(path, buf, total);
    free(buf);
    return s;
}
