/* Sparse point clouds as PLY files (nerfstudio's sparse_pc.ply, "ply_file_path" of a
 * transforms.json). */
#ifndef NRF_SCENE_PLY_H
#define NRF_SCENE_PLY_H

#include "core/status.h"

#include <stddef.h>

/* Reads the x, y, z of every vertex of a PLY file (format ascii or binary_little_endian 1.0;
 * the vertex element first, with scalar properties of any PLY type, x y z among them).
 * Refuses more than NERFC_MAX_POINTS vertices, non-finite coordinates and anything shorter than
 * its header says, with one line naming the file. *xyz is malloc'ed ([n][3]; NULL when n = 0). */
nrf_status nrf_ply_read_points(const char *path, float **xyz, size_t *n);

/* Writes n points as a binary little-endian PLY (float x y z), atomically. */
nrf_status nrf_ply_write_points(const char *path, const float *xyz, size_t n);

#endif
