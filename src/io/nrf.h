/* The .nrf model file: a self-describing, versioned, little-endian container holding typed
 * key/value metadata and a directory of named, CRC32-checked tensors. The byte-exact layout and
 * the compatibility rules are in docs/format.md.
 *
 * Writing: build an nrf_mf_writer (metadata and tensors are copied into it), then nrf_mf_write()
 * writes the file atomically (temporary + rename), so a failed write never replaces a good file.
 *
 * Reading: nrf_mf_open() reads the whole file into one 64-byte-aligned buffer and validates
 * everything (magic, version, every size/offset/count against the file length, header CRC,
 * every tensor CRC) before it returns. Afterwards, metadata and tensor data are served as
 * pointers into that buffer, valid until nrf_mf_close(). Unknown keys, and keys of value types
 * this build does not know, are ignored; an unknown tensor dtype is an error. */
#ifndef NRF_IO_NRF_H
#define NRF_IO_NRF_H

#include "core/status.h"

#include <stddef.h>
#include <stdint.h>
#include <stdio.h>

#define NRF_MF_MAGIC "NRFC\r\n\x1a\n" /* 8 bytes, see docs/format.md */
#define NRF_MF_MAGIC_LEN 8
#define NRF_MF_MAJOR 1 /* structural changes: readers reject a newer major */
#define NRF_MF_MINOR 0 /* additions only: readers accept any minor of their major */

/* Limits, checked by the writer (so it never writes an unreadable file) and by the reader
 * (before any size from the file is trusted). */
#define NRF_MF_MAX_FILE (4ull << 30) /* 4 GiB */
#define NRF_MF_MAX_KEYS 100000
#define NRF_MF_MAX_TENSORS 100000
#define NRF_MF_MAX_NAME 255        /* key / tensor name length in bytes */
#define NRF_MF_MAX_STR (64u << 20) /* string value length in bytes (64 MiB) */
#define NRF_MF_MAX_F64S (1 << 24)  /* elements of an f64 array */
#define NRF_MF_MAX_NDIM 4
#define NRF_MF_TENSOR_ALIGN 64 /* tensor data offsets in the file are multiples of this */

typedef enum {
    NRF_DTYPE_F32 = 0,
    NRF_DTYPE_U8 = 1,
    NRF_DTYPE_U32 = 2,
    NRF_DTYPE_BF16 = 3
} nrf_dtype;

/* Metadata value type codes as stored in the file. */
typedef enum {
    NRF_MF_I64 = 1,
    NRF_MF_F64 = 2,
    NRF_MF_STR = 3, /* UTF-8, NUL-terminated in the file */
    NRF_MF_F64S = 4 /* array of f64 */
} nrf_mf_type;

/* Bytes per element (0 for an unknown dtype) and a short name ("f32", ...; "?" if unknown). */
size_t nrf_dtype_size(nrf_dtype dt);
const char *nrf_dtype_name(nrf_dtype dt);

/* ---- writer ---- */

typedef struct nrf_mf_writer nrf_mf_writer; /* opaque */

/* NULL on allocation failure (message set). */
nrf_mf_writer *nrf_mf_writer_new(void);
void nrf_mf_writer_free(nrf_mf_writer *w);

/* Keys: 1..NRF_MF_MAX_NAME bytes of printable ASCII without spaces, dotted by convention
 * ("field.arch", "scene.aabb", "train.step", "config.json"). Setting an existing key replaces
 * its value (and type). Strings must be valid UTF-8 of at most NRF_MF_MAX_STR bytes. */
nrf_status nrf_mf_set_i64(nrf_mf_writer *w, const char *key, int64_t v);
nrf_status nrf_mf_set_f64(nrf_mf_writer *w, const char *key, double v);
nrf_status nrf_mf_set_str(nrf_mf_writer *w, const char *key, const char *v);
/* n in 0..NRF_MF_MAX_F64S; v may be NULL when n == 0. */
nrf_status nrf_mf_set_f64s(nrf_mf_writer *w, const char *key, const double *v, int n);

/* Adds a tensor. The data (product of shape[0..ndim) elements of dt) is COPIED, so the caller
 * may free or modify it right after the call. ndim is 0..4 (0: a scalar, one element); each
 * dimension must be >= 0. Names follow the key rules and must be unique. */
nrf_status nrf_mf_add_tensor(nrf_mf_writer *w, const char *name, nrf_dtype dt, int ndim,
                             const int64_t *shape, const void *data);

/* Writes the file atomically (via nrf_atomic_file). The writer stays usable afterwards. */
nrf_status nrf_mf_write(nrf_mf_writer *w, const char *path);

/* Low-level hooks for tests and forward-compatibility tooling: a metadata entry with an
 * arbitrary type code and raw value bytes, and the version stamped in the file (defaults to
 * NRF_MF_MAJOR.NRF_MF_MINOR). Normal code never needs these. */
nrf_status nrf_mf_set_raw(nrf_mf_writer *w, const char *key, uint16_t type, const void *bytes,
                          uint32_t len);
void nrf_mf_writer_set_version(nrf_mf_writer *w, uint16_t major, uint16_t minor);

/* ---- reader ---- */

typedef struct nrf_mf nrf_mf; /* opaque reader, owns the file bytes */

/* Reads and validates everything, including all CRCs. On error *out is NULL and the message
 * names the file and the problem. */
nrf_status nrf_mf_open(nrf_mf **out, const char *path);
/* Same, from bytes in memory (copied); name is used in messages. */
nrf_status nrf_mf_open_buffer(nrf_mf **out, const char *name, const void *data, size_t len);
void nrf_mf_close(nrf_mf *r);

/* Getters return NRF_OK, or an error naming the file and key if missing / wrong type. */
nrf_status nrf_mf_get_i64(const nrf_mf *r, const char *key, int64_t *v);
nrf_status nrf_mf_get_f64(const nrf_mf *r, const char *key, double *v);
nrf_status nrf_mf_get_str(const nrf_mf *r, const char *key, const char **v); /* valid until close */
nrf_status nrf_mf_get_f64s(const nrf_mf *r, const char *key, const double **v, int *n);
int nrf_mf_has(const nrf_mf *r, const char *key);

/* Finds a tensor; checks dtype and (if expect_count >= 0) that the element count matches, else
 * an error naming the tensor. data points into the reader's buffer (64-byte aligned, valid until
 * close). Any of data, ndim, shape may be NULL; unused shape entries are set to 0. */
nrf_status nrf_mf_tensor(const nrf_mf *r, const char *name, nrf_dtype dt, int64_t expect_count,
                         const void **data, int *ndim, int64_t shape[4]);
int nrf_mf_has_tensor(const nrf_mf *r, const char *name);

/* Format version found in the file, and the file's name as given to open. */
void nrf_mf_version(const nrf_mf *r, int *major, int *minor);
const char *nrf_mf_path(const nrf_mf *r);
/* Number of tensors, and the i-th in file order (0 <= i < count); name/dt/ndim/shape may be NULL.
 */
int nrf_mf_tensor_count(const nrf_mf *r);
void nrf_mf_tensor_at(const nrf_mf *r, int i, const char **name, nrf_dtype *dt, int *ndim,
                      int64_t shape[4]);

/* For `nerfc info FILE`: version, all metadata (long strings abbreviated, JSON strings
 * pretty-printed and abbreviated), the tensor directory (name, dtype, shape, bytes, crc), the
 * total parameter count (elements of f32/bf16 tensors) and the file size. */
void nrf_mf_print(const nrf_mf *r, FILE *out);

#endif
