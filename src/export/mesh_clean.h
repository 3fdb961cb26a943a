/* Mesh clean-up after marching cubes: connected pieces (floaters) dropped, quadric simplification
 * (Debian's libmeshoptimizer), unreferenced vertices removed. Meshes without uv or texture. */
#ifndef NRF_EXPORT_MESH_CLEAN_H
#define NRF_EXPORT_MESH_CLEAN_H

#include "export/mesh.h"

/* Connected pieces (triangles sharing a vertex) of m, largest first by triangle count: drops
 * every piece below min_frac of all triangles and, with keep_n > 0, every piece after the
 * keep_n largest; the largest piece always stays. Vertices no triangle uses any more are
 * removed (order kept). n_comp / n_kept / tris_dropped (each may be NULL) receive the count of
 * pieces before, the count kept and the triangles dropped. */
nrf_status nrf_mesh_keep_components(nrf_mesh *m, int keep_n, float min_frac, int *n_comp,
                                    int *n_kept, int *tris_dropped);

/* Sizes of the connected pieces of m in triangles, largest first: *sizes (malloc'ed, caller
 * frees) [*n]. */
nrf_status nrf_mesh_component_sizes(const nrf_mesh *m, int **sizes, int *n);

/* Quadric edge-collapse simplification to at most max_tris triangles (meshopt_simplify, which
 * keeps each surviving vertex where it was, so normals and colours stay valid, and the
 * topology where it can; where it stops short, meshopt_simplifySloppy finishes). Nothing to do
 * when m has max_tris or fewer. Unreferenced vertices are removed. */
nrf_status nrf_mesh_simplify(nrf_mesh *m, int max_tris);

/* Removes the vertices no triangle uses (order kept; uv / rgb / normal follow). */
nrf_status nrf_mesh_compact(nrf_mesh *m);

#endif
