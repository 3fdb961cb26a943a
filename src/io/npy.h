/* NumPy .npy reader (format versions 1.0, 2.0 and 3.0). The header is a Python dict literal
 * with exactly the keys 'descr', 'fortran_order' and 'shape'. Supported dtypes: '<f8', '<f4',
 * '>f8', '>f4' and '|u1' (also written '<u1', '>u1', 'u1'); every value is converted to double.
 * Fortran-ordered arrays are transposed on load, so out->data is always C order (last index
 * fastest). At most NRF_NPY_MAX_DIMS dimensions; shape () is a scalar with one element.
 * Everything is checked before the data buffer is allocated: the header length against the
 * file, the shape product against overflow, and shape product * itemsize against the bytes
 * that follow the header (which must match exactly). Errors are one line naming the file. */
#ifndef NRF_IO_NPY_H
#define NRF_IO_NPY_H

#include "core/status.h"

#include <stddef.h>

#define NRF_NPY_MAX_DIMS 4
#define NRF_NPY_MAX_HEADER 65536 /* longest accepted header dict, in bytes */

typedef struct {
    int ndim;                       /* 0 .. NRF_NPY_MAX_DIMS */
    size_t shape[NRF_NPY_MAX_DIMS]; /* unused entries are 0 */
    size_t count;                   /* product of the shape (1 for a scalar) */
    double *data;                   /* count values in C order (malloc'ed; NULL when count 0) */
} nrf_npy;

/* Reads the whole file, which must be at most max_bytes long. On failure *out is zeroed and
 * nothing is allocated. */
nrf_status nrf_npy_read(const char *path, size_t max_bytes, nrf_npy *out);
void nrf_npy_free(nrf_npy *a);

#endif
