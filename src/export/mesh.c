/* Marching cubes, the model's density grid, and PLY / OBJ writers. */
#include "export/mesh.h"

#include "core/fs.h"
#include "core/log.h"
#include "core/mem.h"
#include "export/gltf.h"
#include "io/image.h"
#include "export/mesh_clean.h"
#include "export/mesh_texture.h"
#include "export/mesh_tsdf.h"
#include "export/mesh_uv.h"
#include "model/view.h"

#include <errno.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>

void nrf_mesh_free(nrf_mesh *m) {
    free(m->pos);
    free(m->normal);
    free(m->rgb);
    free(m->tri);
    free(m->uv);
    free(m->tex);
    memset(m, 0, sizeof *m);
}

/* Cube corners (Bourke's numbering): 0 (0,0,0) 1 (1,0,0) 2 (1,1,0) 3 (0,1,0), 4..7 the same one
 * step up in z. Edge e joins corners; edge_def[e] = axis of the grid edge and the offset of
 * its lower end, so each cube edge maps to one grid edge shared with the neighbouring cubes. */
static const int8_t edge_def[12][4] = {{0, 0, 0, 0}, {1, 1, 0, 0}, {0, 0, 1, 0}, {1, 0, 0, 0},
                                       {0, 0, 0, 1}, {1, 1, 0, 1}, {0, 0, 1, 1}, {1, 0, 0, 1},
                                       {2, 0, 0, 0}, {2, 1, 0, 0}, {2, 1, 1, 0}, {2, 0, 1, 0}};
/* corners of edge e, lower end first (along the edge's axis) */
static const int8_t edge_ends[12][2] = {{0, 1}, {1, 2}, {3, 2}, {0, 3}, {4, 5}, {5, 6},
                                        {7, 6}, {4, 7}, {0, 4}, {1, 5}, {2, 6}, {3, 7}};
static const int8_t corner_off[8][3] = {{0, 0, 0}, {1, 0, 0}, {1, 1, 0}, {0, 1, 0},
                                        {0, 0, 1}, {1, 0, 1}, {1, 1, 1}, {0, 1, 1}};

/* The standard case table (Paul Bourke, "Polygonising a scalar field", 1994, table by Cory
 * Bloyd; public domain). Bit c of the case index is set when corner c is below the iso-level
 * (outside); each row lists edge triples, -1 terminated. With the corner numbering above in a
 * right-handed frame the triples are counter-clockwise seen from the side below the level. */
// clang-format off
static const int8_t tri_table[256][16] = {
    {-1},
    {0, 8, 3, -1},
    {0, 1, 9, -1},
    {1, 8, 3, 9, 8, 1, -1},
    {1, 2, 10, -1},
    {0, 8, 3, 1, 2, 10, -1},
    {9, 2, 10, 0, 2, 9, -1},
    {2, 8, 3, 2, 10, 8, 10, 9, 8, -1},
    {3, 11, 2, -1},
    {0, 11, 2, 8, 11, 0, -1},
    {1, 9, 0, 2, 3, 11, -1},
    {1, 11, 2, 1, 9, 11, 9, 8, 11, -1},
    {3, 10, 1, 11, 10, 3, -1},
    {0, 10, 1, 0, 8, 10, 8, 11, 10, -1},
    {3, 9, 0, 3, 11, 9, 11, 10, 9, -1},
    {9, 8, 10, 10, 8, 11, -1},
    {4, 7, 8, -1},
    {4, 3, 0, 7, 3, 4, -1},
    {0, 1, 9, 8, 4, 7, -1},
    {4, 1, 9, 4, 7, 1, 7, 3, 1, -1},
    {1, 2, 10, 8, 4, 7, -1},
    {3, 4, 7, 3, 0, 4, 1, 2, 10, -1},
    {9, 2, 10, 9, 0, 2, 8, 4, 7, -1},
    {2, 10, 9, 2, 9, 7, 2, 7, 3, 7, 9, 4, -1},
    {8, 4, 7, 3, 11, 2, -1},
    {11, 4, 7, 11, 2, 4, 2, 0, 4, -1},
    {9, 0, 1, 8, 4, 7, 2, 3, 11, -1},
    {4, 7, 11, 9, 4, 11, 9, 11, 2, 9, 2, 1, -1},
    {3, 10, 1, 3, 11, 10, 7, 8, 4, -1},
    {1, 11, 10, 1, 4, 11, 1, 0, 4, 7, 11, 4, -1},
    {4, 7, 8, 9, 0, 11, 9, 11, 10, 11, 0, 3, -1},
    {4, 7, 11, 4, 11, 9, 9, 11, 10, -1},
    {9, 5, 4, -1},
    {9, 5, 4, 0, 8, 3, -1},
    {0, 5, 4, 1, 5, 0, -1},
    {8, 5, 4, 8, 3, 5, 3, 1, 5, -1},
    {1, 2, 10, 9, 5, 4, -1},
    {3, 0, 8, 1, 2, 10, 4, 9, 5, -1},
    {5, 2, 10, 5, 4, 2, 4, 0, 2, -1},
    {2, 10, 5, 3, 2, 5, 3, 5, 4, 3, 4, 8, -1},
    {9, 5, 4, 2, 3, 11, -1},
    {0, 11, 2, 0, 8, 11, 4, 9, 5, -1},
    {0, 5, 4, 0, 1, 5, 2, 3, 11, -1},
    {2, 1, 5, 2, 5, 8, 2, 8, 11, 4, 8, 5, -1},
    {10, 3, 11, 10, 1, 3, 9, 5, 4, -1},
    {4, 9, 5, 0, 8, 1, 8, 10, 1, 8, 11, 10, -1},
    {5, 4, 0, 5, 0, 11, 5, 11, 10, 11, 0, 3, -1},
    {5, 4, 8, 5, 8, 10, 10, 8, 11, -1},
    {9, 7, 8, 5, 7, 9, -1},
    {9, 3, 0, 9, 5, 3, 5, 7, 3, -1},
    {0, 7, 8, 0, 1, 7, 1, 5, 7, -1},
    {1, 5, 3, 3, 5, 7, -1},
    {9, 7, 8, 9, 5, 7, 10, 1, 2, -1},
    {10, 1, 2, 9, 5, 0, 5, 3, 0, 5, 7, 3, -1},
    {8, 0, 2, 8, 2, 5, 8, 5, 7, 10, 5, 2, -1},
    {2, 10, 5, 2, 5, 3, 3, 5, 7, -1},
    {7, 9, 5, 7, 8, 9, 3, 11, 2, -1},
    {9, 5, 7, 9, 7, 2, 9, 2, 0, 2, 7, 11, -1},
    {2, 3, 11, 0, 1, 8, 1, 7, 8, 1, 5, 7, -1},
    {11, 2, 1, 11, 1, 7, 7, 1, 5, -1},
    {9, 5, 8, 8, 5, 7, 10, 1, 3, 10, 3, 11, -1},
    {5, 7, 0, 5, 0, 9, 7, 11, 0, 1, 0, 10, 11, 10, 0, -1},
    {11, 10, 0, 11, 0, 3, 10, 5, 0, 8, 0, 7, 5, 7, 0, -1},
    {11, 10, 5, 7, 11, 5, -1},
    {10, 6, 5, -1},
    {0, 8, 3, 5, 10, 6, -1},
    {9, 0, 1, 5, 10, 6, -1},
    {1, 8, 3, 1, 9, 8, 5, 10, 6, -1},
    {1, 6, 5, 2, 6, 1, -1},
    {1, 6, 5, 1, 2, 6, 3, 0, 8, -1},
    {9, 6, 5, 9, 0, 6, 0, 2, 6, -1},
    {5, 9, 8, 5, 8, 2, 5, 2, 6, 3, 2, 8, -1},
    {2, 3, 11, 10, 6, 5, -1},
    {11, 0, 8, 11, 2, 0, 10, 6, 5, -1},
    {0, 1, 9, 2, 3, 11, 5, 10, 6, -1},
    {5, 10, 6, 1, 9, 2, 9, 11, 2, 9, 8, 11, -1},
    {6, 3, 11, 6, 5, 3, 5, 1, 3, -1},
    {0, 8, 11, 0, 11, 5, 0, 5, 1, 5, 11, 6, -1},
    {3, 11, 6, 0, 3, 6, 0, 6, 5, 0, 5, 9, -1},
    {6, 5, 9, 6, 9, 11, 11, 9, 8, -1},
    {5, 10, 6, 4, 7, 8, -1},
    {4, 3, 0, 4, 7, 3, 6, 5, 10, -1},
    {1, 9, 0, 5, 10, 6, 8, 4, 7, -1},
    {10, 6, 5, 1, 9, 7, 1, 7, 3, 7, 9, 4, -1},
    {6, 1, 2, 6, 5, 1, 4, 7, 8, -1},
    {1, 2, 5, 5, 2, 6, 3, 0, 4, 3, 4, 7, -1},
    {8, 4, 7, 9, 0, 5, 0, 6, 5, 0, 2, 6, -1},
    {7, 3, 9, 7, 9, 4, 3, 2, 9, 5, 9, 6, 2, 6, 9, -1},
    {3, 11, 2, 7, 8, 4, 10, 6, 5, -1},
    {5, 10, 6, 4, 7, 2, 4, 2, 0, 2, 7, 11, -1},
    {0, 1, 9, 4, 7, 8, 2, 3, 11, 5, 10, 6, -1},
    {9, 2, 1, 9, 11, 2, 9, 4, 11, 7, 11, 4, 5, 10, 6, -1},
    {8, 4, 7, 3, 11, 5, 3, 5, 1, 5, 11, 6, -1},
    {5, 1, 11, 5, 11, 6, 1, 0, 11, 7, 11, 4, 0, 4, 11, -1},
    {0, 5, 9, 0, 6, 5, 0, 3, 6, 11, 6, 3, 8, 4, 7, -1},
    {6, 5, 9, 6, 9, 11, 4, 7, 9, 7, 11, 9, -1},
    {10, 4, 9, 6, 4, 10, -1},
    {4, 10, 6, 4, 9, 10, 0, 8, 3, -1},
    {10, 0, 1, 10, 6, 0, 6, 4, 0, -1},
    {8, 3, 1, 8, 1, 6, 8, 6, 4, 6, 1, 10, -1},
    {1, 4, 9, 1, 2, 4, 2, 6, 4, -1},
    {3, 0, 8, 1, 2, 9, 2, 4, 9, 2, 6, 4, -1},
    {0, 2, 4, 4, 2, 6, -1},
    {8, 3, 2, 8, 2, 4, 4, 2, 6, -1},
    {10, 4, 9, 10, 6, 4, 11, 2, 3, -1},
    {0, 8, 2, 2, 8, 11, 4, 9, 10, 4, 10, 6, -1},
    {3, 11, 2, 0, 1, 6, 0, 6, 4, 6, 1, 10, -1},
    {6, 4, 1, 6, 1, 10, 4, 8, 1, 2, 1, 11, 8, 11, 1, -1},
    {9, 6, 4, 9, 3, 6, 9, 1, 3, 11, 6, 3, -1},
    {8, 11, 1, 8, 1, 0, 11, 6, 1, 9, 1, 4, 6, 4, 1, -1},
    {3, 11, 6, 3, 6, 0, 0, 6, 4, -1},
    {6, 4, 8, 11, 6, 8, -1},
    {7, 10, 6, 7, 8, 10, 8, 9, 10, -1},
    {0, 7, 3, 0, 10, 7, 0, 9, 10, 6, 7, 10, -1},
    {10, 6, 7, 1, 10, 7, 1, 7, 8, 1, 8, 0, -1},
    {10, 6, 7, 10, 7, 1, 1, 7, 3, -1},
    {1, 2, 6, 1, 6, 8, 1, 8, 9, 8, 6, 7, -1},
    {2, 6, 9, 2, 9, 1, 6, 7, 9, 0, 9, 3, 7, 3, 9, -1},
    {7, 8, 0, 7, 0, 6, 6, 0, 2, -1},
    {7, 3, 2, 6, 7, 2, -1},
    {2, 3, 11, 10, 6, 8, 10, 8, 9, 8, 6, 7, -1},
    {2, 0, 7, 2, 7, 11, 0, 9, 7, 6, 7, 10, 9, 10, 7, -1},
    {1, 8, 0, 1, 7, 8, 1, 10, 7, 6, 7, 10, 2, 3, 11, -1},
    {11, 2, 1, 11, 1, 7, 10, 6, 1, 6, 7, 1, -1},
    {8, 9, 6, 8, 6, 7, 9, 1, 6, 11, 6, 3, 1, 3, 6, -1},
    {0, 9, 1, 11, 6, 7, -1},
    {7, 8, 0, 7, 0, 6, 3, 11, 0, 11, 6, 0, -1},
    {7, 11, 6, -1},
    {7, 6, 11, -1},
    {3, 0, 8, 11, 7, 6, -1},
    {0, 1, 9, 11, 7, 6, -1},
    {8, 1, 9, 8, 3, 1, 11, 7, 6, -1},
    {10, 1, 2, 6, 11, 7, -1},
    {1, 2, 10, 3, 0, 8, 6, 11, 7, -1},
    {2, 9, 0, 2, 10, 9, 6, 11, 7, -1},
    {6, 11, 7, 2, 10, 3, 10, 8, 3, 10, 9, 8, -1},
    {7, 2, 3, 6, 2, 7, -1},
    {7, 0, 8, 7, 6, 0, 6, 2, 0, -1},
    {2, 7, 6, 2, 3, 7, 0, 1, 9, -1},
    {1, 6, 2, 1, 8, 6, 1, 9, 8, 8, 7, 6, -1},
    {10, 7, 6, 10, 1, 7, 1, 3, 7, -1},
    {10, 7, 6, 1, 7, 10, 1, 8, 7, 1, 0, 8, -1},
    {0, 3, 7, 0, 7, 10, 0, 10, 9, 6, 10, 7, -1},
    {7, 6, 10, 7, 10, 8, 8, 10, 9, -1},
    {6, 8, 4, 11, 8, 6, -1},
    {3, 6, 11, 3, 0, 6, 0, 4, 6, -1},
    {8, 6, 11, 8, 4, 6, 9, 0, 1, -1},
    {9, 4, 6, 9, 6, 3, 9, 3, 1, 11, 3, 6, -1},
    {6, 8, 4, 6, 11, 8, 2, 10, 1, -1},
    {1, 2, 10, 3, 0, 11, 0, 6, 11, 0, 4, 6, -1},
    {4, 11, 8, 4, 6, 11, 0, 2, 9, 2, 10, 9, -1},
    {10, 9, 3, 10, 3, 2, 9, 4, 3, 11, 3, 6, 4, 6, 3, -1},
    {8, 2, 3, 8, 4, 2, 4, 6, 2, -1},
    {0, 4, 2, 4, 6, 2, -1},
    {1, 9, 0, 2, 3, 4, 2, 4, 6, 4, 3, 8, -1},
    {1, 9, 4, 1, 4, 2, 2, 4, 6, -1},
    {8, 1, 3, 8, 6, 1, 8, 4, 6, 6, 10, 1, -1},
    {10, 1, 0, 10, 0, 6, 6, 0, 4, -1},
    {4, 6, 3, 4, 3, 8, 6, 10, 3, 0, 3, 9, 10, 9, 3, -1},
    {10, 9, 4, 6, 10, 4, -1},
    {4, 9, 5, 7, 6, 11, -1},
    {0, 8, 3, 4, 9, 5, 11, 7, 6, -1},
    {5, 0, 1, 5, 4, 0, 7, 6, 11, -1},
    {11, 7, 6, 8, 3, 4, 3, 5, 4, 3, 1, 5, -1},
    {9, 5, 4, 10, 1, 2, 7, 6, 11, -1},
    {6, 11, 7, 1, 2, 10, 0, 8, 3, 4, 9, 5, -1},
    {7, 6, 11, 5, 4, 10, 4, 2, 10, 4, 0, 2, -1},
    {3, 4, 8, 3, 5, 4, 3, 2, 5, 10, 5, 2, 11, 7, 6, -1},
    {7, 2, 3, 7, 6, 2, 5, 4, 9, -1},
    {9, 5, 4, 0, 8, 6, 0, 6, 2, 6, 8, 7, -1},
    {3, 6, 2, 3, 7, 6, 1, 5, 0, 5, 4, 0, -1},
    {6, 2, 8, 6, 8, 7, 2, 1, 8, 4, 8, 5, 1, 5, 8, -1},
    {9, 5, 4, 10, 1, 6, 1, 7, 6, 1, 3, 7, -1},
    {1, 6, 10, 1, 7, 6, 1, 0, 7, 8, 7, 0, 9, 5, 4, -1},
    {4, 0, 10, 4, 10, 5, 0, 3, 10, 6, 10, 7, 3, 7, 10, -1},
    {7, 6, 10, 7, 10, 8, 5, 4, 10, 4, 8, 10, -1},
    {6, 9, 5, 6, 11, 9, 11, 8, 9, -1},
    {3, 6, 11, 0, 6, 3, 0, 5, 6, 0, 9, 5, -1},
    {0, 11, 8, 0, 5, 11, 0, 1, 5, 5, 6, 11, -1},
    {6, 11, 3, 6, 3, 5, 5, 3, 1, -1},
    {1, 2, 10, 9, 5, 11, 9, 11, 8, 11, 5, 6, -1},
    {0, 11, 3, 0, 6, 11, 0, 9, 6, 5, 6, 9, 1, 2, 10, -1},
    {11, 8, 5, 11, 5, 6, 8, 0, 5, 10, 5, 2, 0, 2, 5, -1},
    {6, 11, 3, 6, 3, 5, 2, 10, 3, 10, 5, 3, -1},
    {5, 8, 9, 5, 2, 8, 5, 6, 2, 3, 8, 2, -1},
    {9, 5, 6, 9, 6, 0, 0, 6, 2, -1},
    {1, 5, 8, 1, 8, 0, 5, 6, 8, 3, 8, 2, 6, 2, 8, -1},
    {1, 5, 6, 2, 1, 6, -1},
    {1, 3, 6, 1, 6, 10, 3, 8, 6, 5, 6, 9, 8, 9, 6, -1},
    {10, 1, 0, 10, 0, 6, 9, 5, 0, 5, 6, 0, -1},
    {0, 3, 8, 5, 6, 10, -1},
    {10, 5, 6, -1},
    {11, 5, 10, 7, 5, 11, -1},
    {11, 5, 10, 11, 7, 5, 8, 3, 0, -1},
    {5, 11, 7, 5, 10, 11, 1, 9, 0, -1},
    {10, 7, 5, 10, 11, 7, 9, 8, 1, 8, 3, 1, -1},
    {11, 1, 2, 11, 7, 1, 7, 5, 1, -1},
    {0, 8, 3, 1, 2, 7, 1, 7, 5, 7, 2, 11, -1},
    {9, 7, 5, 9, 2, 7, 9, 0, 2, 2, 11, 7, -1},
    {7, 5, 2, 7, 2, 11, 5, 9, 2, 3, 2, 8, 9, 8, 2, -1},
    {2, 5, 10, 2, 3, 5, 3, 7, 5, -1},
    {8, 2, 0, 8, 5, 2, 8, 7, 5, 10, 2, 5, -1},
    {9, 0, 1, 5, 10, 3, 5, 3, 7, 3, 10, 2, -1},
    {9, 8, 2, 9, 2, 1, 8, 7, 2, 10, 2, 5, 7, 5, 2, -1},
    {1, 3, 5, 3, 7, 5, -1},
    {0, 8, 7, 0, 7, 1, 1, 7, 5, -1},
    {9, 0, 3, 9, 3, 5, 5, 3, 7, -1},
    {9, 8, 7, 5, 9, 7, -1},
    {5, 8, 4, 5, 10, 8, 10, 11, 8, -1},
    {5, 0, 4, 5, 11, 0, 5, 10, 11, 11, 3, 0, -1},
    {0, 1, 9, 8, 4, 10, 8, 10, 11, 10, 4, 5, -1},
    {10, 11, 4, 10, 4, 5, 11, 3, 4, 9, 4, 1, 3, 1, 4, -1},
    {2, 5, 1, 2, 8, 5, 2, 11, 8, 4, 5, 8, -1},
    {0, 4, 11, 0, 11, 3, 4, 5, 11, 2, 11, 1, 5, 1, 11, -1},
    {0, 2, 5, 0, 5, 9, 2, 11, 5, 4, 5, 8, 11, 8, 5, -1},
    {9, 4, 5, 2, 11, 3, -1},
    {2, 5, 10, 3, 5, 2, 3, 4, 5, 3, 8, 4, -1},
    {5, 10, 2, 5, 2, 4, 4, 2, 0, -1},
    {3, 10, 2, 3, 5, 10, 3, 8, 5, 4, 5, 8, 0, 1, 9, -1},
    {5, 10, 2, 5, 2, 4, 1, 9, 2, 9, 4, 2, -1},
    {8, 4, 5, 8, 5, 3, 3, 5, 1, -1},
    {0, 4, 5, 1, 0, 5, -1},
    {8, 4, 5, 8, 5, 3, 9, 0, 5, 0, 3, 5, -1},
    {9, 4, 5, -1},
    {4, 11, 7, 4, 9, 11, 9, 10, 11, -1},
    {0, 8, 3, 4, 9, 7, 9, 11, 7, 9, 10, 11, -1},
    {1, 10, 11, 1, 11, 4, 1, 4, 0, 7, 4, 11, -1},
    {3, 1, 4, 3, 4, 8, 1, 10, 4, 7, 4, 11, 10, 11, 4, -1},
    {4, 11, 7, 9, 11, 4, 9, 2, 11, 9, 1, 2, -1},
    {9, 7, 4, 9, 11, 7, 9, 1, 11, 2, 11, 1, 0, 8, 3, -1},
    {11, 7, 4, 11, 4, 2, 2, 4, 0, -1},
    {11, 7, 4, 11, 4, 2, 8, 3, 4, 3, 2, 4, -1},
    {2, 9, 10, 2, 7, 9, 2, 3, 7, 7, 4, 9, -1},
    {9, 10, 7, 9, 7, 4, 10, 2, 7, 8, 7, 0, 2, 0, 7, -1},
    {3, 7, 10, 3, 10, 2, 7, 4, 10, 1, 10, 0, 4, 0, 10, -1},
    {1, 10, 2, 8, 7, 4, -1},
    {4, 9, 1, 4, 1, 7, 7, 1, 3, -1},
    {4, 9, 1, 4, 1, 7, 0, 8, 1, 8, 7, 1, -1},
    {4, 0, 3, 7, 4, 3, -1},
    {4, 8, 7, -1},
    {9, 10, 8, 10, 11, 8, -1},
    {3, 0, 9, 3, 9, 11, 11, 9, 10, -1},
    {0, 1, 10, 0, 10, 8, 8, 10, 11, -1},
    {3, 1, 10, 11, 3, 10, -1},
    {1, 2, 11, 1, 11, 9, 9, 11, 8, -1},
    {3, 0, 9, 3, 9, 11, 1, 2, 9, 2, 11, 9, -1},
    {0, 2, 11, 8, 0, 11, -1},
    {3, 2, 11, -1},
    {2, 3, 8, 2, 8, 10, 10, 8, 9, -1},
    {9, 10, 2, 0, 9, 2, -1},
    {2, 3, 8, 2, 8, 10, 0, 1, 8, 1, 10, 8, -1},
    {1, 10, 2, -1},
    {1, 3, 8, 9, 1, 8, -1},
    {0, 9, 1, -1},
    {0, 3, 8, -1},
    {-1},
};
// clang-format on

typedef struct {
    float *pos, *nrm;
    int32_t *tri;
    size_t nv, cap_v, nt, cap_t;
} mc_out;

static int grow(void **p, size_t *cap, size_t need, size_t elem) {
    if (need <= *cap) return 1;
    size_t c = *cap ? *cap : 4096;
    while (c < need) c *= 2;
    void *q = realloc(*p, c * elem);
    if (!q) return 0;
    *p = q;
    *cap = c;
    return 1;
}

static int grow_vertices(mc_out *o) {
    if (o->nv < o->cap_v) return 1;
    size_t c = o->cap_v ? 2 * o->cap_v : 4096;
    float *p = realloc(o->pos, sizeof(float) * 3 * c);
    if (!p) return 0;
    o->pos = p;
    p = realloc(o->nrm, sizeof(float) * 3 * c);
    if (!p) return 0;
    o->nrm = p;
    o->cap_v = c;
    return 1;
}

/* Central-difference gradient of v at grid point (i, j, k) (one-sided on the border). */
static void grid_grad(const float *v, const int d[3], const float sp[3], int i, int j, int k,
                      float g[3]) {
    int p[3] = {i, j, k};
    size_t stride[3] = {1, (size_t)d[0], (size_t)d[0] * d[1]};
    size_t at = (size_t)i + stride[1] * j + stride[2] * k;
    for (int a = 0; a < 3; a++) {
        int lo = p[a] > 0 ? 1 : 0, hi = p[a] < d[a] - 1 ? 1 : 0;
        if (lo + hi == 0) {
            g[a] = 0;
            continue;
        }
        float vh = v[at + hi * stride[a]], vl = v[at - lo * stride[a]];
        g[a] = (vh - vl) / ((float)(lo + hi) * sp[a]);
    }
}

nrf_status nrf_marching_cubes(nrf_mesh *out, const float *values, const int dims[3],
                              const float origin[3], const float spacing[3], float iso) {
    memset(out, 0, sizeof *out);
    const int nx = dims[0], ny = dims[1], nz = dims[2];
    if (nx < 2 || ny < 2 || nz < 2)
        return nrf_fail(NRF_ERR_ARG, "marching cubes: grid %dx%dx%d, needs at least 2 per axis", nx,
                        ny, nz);
    if (!isfinite(iso)) return nrf_fail(NRF_ERR_ARG, "marching cubes: iso-level is not finite");
    size_t layer = (size_t)nx * ny;
    /* vertex ids of the grid edges touching the current slab of cubes (k .. k+1): x and y edges
     * of both layers (slot = layer & 1), z edges between them; -1 = none yet */
    int32_t *ex[2], *ey[2], *ez;
    ex[0] = malloc(sizeof(int32_t) * layer * 5);
    if (!ex[0]) return nrf_fail(NRF_ERR_NOMEM, "marching cubes: out of memory");
    ex[1] = ex[0] + layer;
    ey[0] = ex[0] + 2 * layer;
    ey[1] = ex[0] + 3 * layer;
    ez = ex[0] + 4 * layer;
    memset(ex[0], 0xff, sizeof(int32_t) * layer * 5);
    mc_out o = {0};
    nrf_status s = NRF_OK;
    for (int k = 0; k < nz - 1 && s == NRF_OK; k++) {
        int up = (k + 1) & 1;
        if (k > 0) {
            memset(ex[up], 0xff, sizeof(int32_t) * layer);
            memset(ey[up], 0xff, sizeof(int32_t) * layer);
            memset(ez, 0xff, sizeof(int32_t) * layer);
        }
        for (int j = 0; j < ny - 1 && s == NRF_OK; j++)
            for (int i = 0; i < nx - 1; i++) {
                size_t base = (size_t)i + (size_t)nx * j + layer * k;
                float cv[8];
                int cube = 0;
                for (int c = 0; c < 8; c++) {
                    cv[c] = values[base + corner_off[c][0] + (size_t)nx * corner_off[c][1] +
                                   layer * corner_off[c][2]];
                    /* NaN counts as outside */
                    if (!(cv[c] >= iso)) cube |= 1 << c;
                }
                if (cube == 0 || cube == 255) continue;
                int32_t vid[12];
                for (int e = 0; e < 12; e++) {
                    vid[e] = -1;
                    /* only edges whose corners differ carry a vertex */
                    int ca = edge_ends[e][0], cb = edge_ends[e][1];
                    if (((cube >> ca) & 1) == ((cube >> cb) & 1)) continue;
                    int ax = edge_def[e][0], gi = i + edge_def[e][1], gj = j + edge_def[e][2],
                        gk = k + edge_def[e][3];
                    size_t cell = (size_t)gi + (size_t)nx * gj;
                    int32_t *slot = ax == 0   ? &ex[gk & 1][cell]
                                    : ax == 1 ? &ey[gk & 1][cell]
                                              : &ez[cell];
                    if (*slot < 0) {
                        /* a new vertex on the grid edge from lower end ca to upper end cb */
                        if (o.nv >= (size_t)INT32_MAX) {
                            s = nrf_fail(NRF_ERR_LIMIT, "marching cubes: over 2^31 vertices");
                            break;
                        }
                        if (!grow_vertices(&o)) {
                            s = nrf_fail(NRF_ERR_NOMEM, "marching cubes: out of memory");
                            break;
                        }
                        float v0 = cv[ca], v1 = cv[cb];
                        float t = v1 != v0 ? (iso - v0) / (v1 - v0) : 0.5f;
                        if (!(t >= 0.0f)) t = 0.0f;
                        if (t > 1.0f) t = 1.0f;
                        float p[3] = {(float)gi, (float)gj, (float)gk};
                        p[ax] += t;
                        float g0[3], g1[3];
                        int q[3] = {gi, gj, gk};
                        grid_grad(values, dims, spacing, q[0], q[1], q[2], g0);
                        q[ax]++;
                        grid_grad(values, dims, spacing, q[0], q[1], q[2], g1);
                        float *vp = o.pos + 3 * o.nv, *vn = o.nrm + 3 * o.nv;
                        for (int a = 0; a < 3; a++) {
                            vp[a] = origin[a] + spacing[a] * p[a];
                            vn[a] = -((1.0f - t) * g0[a] + t * g1[a]);
                        }
                        *slot = (int32_t)o.nv++;
                    }
                    vid[e] = *slot;
                }
                if (s != NRF_OK) break;
                const int8_t *row = tri_table[cube];
                for (int r = 0; row[r] >= 0; r += 3) {
                    if (o.nt >= (size_t)INT32_MAX) {
                        s = nrf_fail(NRF_ERR_LIMIT, "marching cubes: over 2^31 triangles");
                        break;
                    }
                    if (!grow((void **)&o.tri, &o.cap_t, o.nt + 1, sizeof(int32_t) * 3)) {
                        s = nrf_fail(NRF_ERR_NOMEM, "marching cubes: out of memory");
                        break;
                    }
                    int32_t *t = o.tri + 3 * o.nt++;
                    t[0] = vid[row[r]];
                    t[1] = vid[row[r + 1]];
                    t[2] = vid[row[r + 2]];
                    NRF_ASSERT(t[0] >= 0 && t[1] >= 0 && t[2] >= 0);
                }
            }
    }
    free(ex[0]);
    if (s != NRF_OK) {
        free(o.pos);
        free(o.nrm);
        free(o.tri);
        return s;
    }
    /* normals: unit gradient; where it vanishes, the area-weighted triangle normals */
    float *acc = NULL;
    for (size_t v = 0; v < o.nv; v++) {
        float *n = o.nrm + 3 * v;
        float l = sqrtf(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
        if (l > 1e-20f && isfinite(l)) {
            n[0] /= l, n[1] /= l, n[2] /= l;
        } else {
            n[0] = n[1] = n[2] = NAN;
            if (!acc) acc = calloc(3 * o.nv, sizeof(float));
        }
    }
    if (acc) {
        for (size_t f = 0; f < o.nt; f++) {
            const int32_t *t = o.tri + 3 * f;
            const float *a = o.pos + 3 * t[0], *b = o.pos + 3 * t[1], *c = o.pos + 3 * t[2];
            float u[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]};
            float w[3] = {c[0] - a[0], c[1] - a[1], c[2] - a[2]};
            float fn[3] = {u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2],
                           u[0] * w[1] - u[1] * w[0]};
            for (int q = 0; q < 3; q++)
                for (int a2 = 0; a2 < 3; a2++) acc[3 * (size_t)t[q] + a2] += fn[a2];
        }
        for (size_t v = 0; v < o.nv; v++) {
            float *n = o.nrm + 3 * v;
            if (!isnan(n[0])) continue;
            float *m = acc + 3 * v;
            float l = sqrtf(m[0] * m[0] + m[1] * m[1] + m[2] * m[2]);
            if (l > 0) {
                n[0] = m[0] / l, n[1] = m[1] / l, n[2] = m[2] / l;
            } else {
                n[0] = n[1] = 0, n[2] = 1;
            }
        }
        free(acc);
    }
    out->n_verts = (int)o.nv;
    out->n_tris = (int)o.nt;
    out->pos = o.pos;
    out->normal = o.nrm;
    out->tri = o.tri;
    return NRF_OK;
}

/* ---- writers ---- */

static void put_f32(uint8_t *p, float f) {
    uint32_t u;
    memcpy(&u, &f, 4);
    p[0] = (uint8_t)u, p[1] = (uint8_t)(u >> 8), p[2] = (uint8_t)(u >> 16),
    p[3] = (uint8_t)(u >> 24);
}

static void put_i32(uint8_t *p, int32_t i) {
    uint32_t u = (uint32_t)i;
    p[0] = (uint8_t)u, p[1] = (uint8_t)(u >> 8), p[2] = (uint8_t)(u >> 16),
    p[3] = (uint8_t)(u >> 24);
}

static nrf_status write_fail(nrf_atomic_file *af, const char *path) {
    int err = errno;
    nrf_atomic_abort(af);
    return nrf_fail(NRF_ERR_IO, "%s: write failed: %s", path, strerror(err ? err : EIO));
}

nrf_status nrf_mesh_texture_path(const char *path, char *out, size_t cap) {
    return nrf_path_with_ext(path, ".png", out, cap);
}

static const char *base_name(const char *path) {
    const char *s = strrchr(path, '/');
    return s ? s + 1 : path;
}

static int has_texture(const nrf_mesh *m) {
    return m->uv && m->tex && m->tex_w > 0 && m->tex_h > 0;
}

/* the texture as NAME.png beside path (atomic); its file name goes to name */
static nrf_status write_texture(const nrf_mesh *m, const char *path, char *name, size_t cap) {
    char png[4200];
    NRF_TRY(nrf_mesh_texture_path(path, png, sizeof png));
    if (strlen(base_name(png)) + 1 > cap) return nrf_fail(NRF_ERR_ARG, "%s: name too long", png);
    strcpy(name, base_name(png));
    nrf_image img = {m->tex_w, m->tex_h, 3, m->tex};
    return nrf_image_write_png(png, &img);
}

nrf_status nrf_mesh_write_ply(const nrf_mesh *m, const char *path) {
    char tex[1024] = "";
    int textured = has_texture(m);
    if (textured) NRF_TRY(write_texture(m, path, tex, sizeof tex));
    nrf_atomic_file af;
    NRF_TRY(nrf_atomic_open(&af, path));
    errno = 0;
    fprintf(af.f, "ply\nformat binary_little_endian 1.0\ncomment written by nerfc\n");
    if (textured) fprintf(af.f, "comment TextureFile %s\n", tex);
    fprintf(af.f, "element vertex %d\nproperty float x\nproperty float y\nproperty float z\n",
            m->n_verts);
    if (m->normal) fprintf(af.f, "property float nx\nproperty float ny\nproperty float nz\n");
    if (textured) fprintf(af.f, "property float s\nproperty float t\n");
    if (m->rgb) fprintf(af.f, "property uchar red\nproperty uchar green\nproperty uchar blue\n");
    if (m->tri)
        fprintf(af.f, "element face %d\nproperty list uchar int vertex_indices\n", m->n_tris);
    fprintf(af.f, "end_header\n");
    if (ferror(af.f)) return write_fail(&af, path);
    size_t rec = 12 + (m->normal ? 12 : 0) + (textured ? 8 : 0) + (m->rgb ? 3 : 0);
    enum { CHUNK = 4096 };
    uint8_t *buf = malloc(CHUNK * (rec > 13 ? rec : 13));
    if (!buf) {
        nrf_atomic_abort(&af);
        return nrf_fail(NRF_ERR_NOMEM, "%s: out of memory", path);
    }
    for (int v0 = 0; v0 < m->n_verts; v0 += CHUNK) {
        int cnt = m->n_verts - v0 < CHUNK ? m->n_verts - v0 : CHUNK;
        uint8_t *p = buf;
        for (int v = v0; v < v0 + cnt; v++) {
            for (int a = 0; a < 3; a++, p += 4) put_f32(p, m->pos[3 * (size_t)v + a]);
            if (m->normal)
                for (int a = 0; a < 3; a++, p += 4) put_f32(p, m->normal[3 * (size_t)v + a]);
            if (textured) {
                put_f32(p, m->uv[2 * (size_t)v]);
                put_f32(p + 4, 1.0f - m->uv[2 * (size_t)v + 1]);
                p += 8;
            }
            if (m->rgb)
                for (int a = 0; a < 3; a++) *p++ = m->rgb[3 * (size_t)v + a];
        }
        if (fwrite(buf, 1, (size_t)(p - buf), af.f) != (size_t)(p - buf)) {
            free(buf);
            return write_fail(&af, path);
        }
    }
    if (m->tri)
        for (int f0 = 0; f0 < m->n_tris; f0 += CHUNK) {
            int cnt = m->n_tris - f0 < CHUNK ? m->n_tris - f0 : CHUNK;
            uint8_t *p = buf;
            for (int f = f0; f < f0 + cnt; f++) {
                *p++ = 3;
                for (int a = 0; a < 3; a++, p += 4) put_i32(p, m->tri[3 * (size_t)f + a]);
            }
            if (fwrite(buf, 1, (size_t)(p - buf), af.f) != (size_t)(p - buf)) {
                free(buf);
                return write_fail(&af, path);
            }
        }
    free(buf);
    return nrf_atomic_commit(&af);
}

nrf_status nrf_mesh_write_obj(const nrf_mesh *m, const char *path) {
    int textured = has_texture(m) && m->tri;
    char tex[1024] = "", mtl[4200];
    if (textured) {
        NRF_TRY(write_texture(m, path, tex, sizeof tex));
        NRF_TRY(nrf_path_with_ext(path, ".mtl", mtl, sizeof mtl));
        char body[1400];
        int n = snprintf(body, sizeof body,
                         "# written by nerfc\nnewmtl nerfc_texture\nKa 1 1 1\nKd 1 1 1\nKs 0 0 "
                         "0\nd 1\nillum 1\nmap_Kd %s\n",
                         tex);
        NRF_TRY(nrf_write_file_atomic(mtl, body, (size_t)n));
    }
    nrf_atomic_file af;
    NRF_TRY(nrf_atomic_open(&af, path));
    errno = 0;
    FILE *f = af.f;
    fprintf(f, "# written by nerfc: %d vertices, %d triangles\n", m->n_verts,
            m->tri ? m->n_tris : 0);
    if (textured) fprintf(f, "mtllib %s\n", base_name(mtl));
    for (int v = 0; v < m->n_verts && !ferror(f); v++) {
        const float *p = m->pos + 3 * (size_t)v;
        if (m->rgb) {
            const uint8_t *c = m->rgb + 3 * (size_t)v;
            fprintf(f, "v %.7g %.7g %.7g %.4g %.4g %.4g\n", p[0], p[1], p[2], c[0] / 255.0,
                    c[1] / 255.0, c[2] / 255.0);
        } else {
            fprintf(f, "v %.7g %.7g %.7g\n", p[0], p[1], p[2]);
        }
    }
    if (m->normal)
        for (int v = 0; v < m->n_verts && !ferror(f); v++) {
            const float *n = m->normal + 3 * (size_t)v;
            fprintf(f, "vn %.5g %.5g %.5g\n", n[0], n[1], n[2]);
        }
    if (textured) {
        for (int v = 0; v < m->n_verts && !ferror(f); v++)
            fprintf(f, "vt %.7g %.7g\n", m->uv[2 * (size_t)v], 1.0f - m->uv[2 * (size_t)v + 1]);
        fprintf(f, "usemtl nerfc_texture\n");
    }
    if (m->tri)
        for (int t = 0; t < m->n_tris && !ferror(f); t++) {
            const int32_t *q = m->tri + 3 * (size_t)t;
            if (textured && m->normal)
                fprintf(f, "f %d/%d/%d %d/%d/%d %d/%d/%d\n", q[0] + 1, q[0] + 1, q[0] + 1, q[1] + 1,
                        q[1] + 1, q[1] + 1, q[2] + 1, q[2] + 1, q[2] + 1);
            else if (textured)
                fprintf(f, "f %d/%d %d/%d %d/%d\n", q[0] + 1, q[0] + 1, q[1] + 1, q[1] + 1,
                        q[2] + 1, q[2] + 1);
            else if (m->normal)
                fprintf(f, "f %d//%d %d//%d %d//%d\n", q[0] + 1, q[0] + 1, q[1] + 1, q[1] + 1,
                        q[2] + 1, q[2] + 1);
            else
                fprintf(f, "f %d %d %d\n", q[0] + 1, q[1] + 1, q[2] + 1);
        }
    if (ferror(f)) return write_fail(&af, path);
    return nrf_atomic_commit(&af);
}

static int has_ext(const char *path, const char *ext) {
    size_t n = strlen(path), e = strlen(ext);
    return n > e && !strcasecmp(path + n - e, ext);
}

nrf_mesh_format nrf_mesh_format_of(const char *path) {
    if (has_ext(path, ".ply")) return NRF_MESH_FMT_PLY;
    if (has_ext(path, ".obj")) return NRF_MESH_FMT_OBJ;
    if (has_ext(path, ".glb")) return NRF_MESH_FMT_GLB;
    if (has_ext(path, ".gltf")) return NRF_MESH_FMT_GLTF;
    return NRF_MESH_FMT_NONE;
}

nrf_status nrf_mesh_write(const nrf_mesh *m, const char *path) {
    switch (nrf_mesh_format_of(path)) {
    case NRF_MESH_FMT_PLY:
        return nrf_mesh_write_ply(m, path);
    case NRF_MESH_FMT_OBJ:
        return nrf_mesh_write_obj(m, path);
    case NRF_MESH_FMT_GLB:
        return nrf_mesh_write_gltf(m, path, 1, NULL);
    case NRF_MESH_FMT_GLTF:
        return nrf_mesh_write_gltf(m, path, 0, NULL);
    default:
        break;
    }
    return nrf_fail(NRF_ERR_ARG, "%s: unknown mesh format (use .ply, .obj, .glb or .gltf)", path);
}

float nrf_mesh_default_threshold(const nrf_model *m) {
    float side = 0;
    for (int a = 0; a < 3; a++) side = fmaxf(side, m->aabb[a + 3] - m->aabb[a]);
    if (!(side > 0) || !isfinite(side)) side = 3.0f; /* the Blender scenes' box */
    return (float)M_LN2 / (side / 64.0f);
}

void nrf_mesh_opts_default(nrf_mesh_opts *o) {
    memset(o, 0, sizeof *o);
    o->resolution = 0; /* 320 density, 256 TSDF (docs/mesh.md: 25.19 dB on lego at 320, 24.87 at
                          256; the cup's TSDF measured at 256) */
    o->colors = 1;
    o->progress = 1;
    o->method = NRF_MESH_AUTO;
    o->faces = 300000;
    o->min_component = 0.01f;
    o->texture_size = 2048;
    o->tsdf_trunc = 4.0f;
    o->tsdf_downscale = 1;
    o->drop_hidden = 1;
}

static uint8_t to_u8(float v) {
    if (!(v > 0.0f)) return 0;
    if (v >= 1.0f) return 255;
    return (uint8_t)(v * 255.0f + 0.5f);
}

void nrf_export_orbit_camera(const nrf_model *m, int k, int n, int w, int h, nrf_camera *cam) {
    nrf_model v = *m; /* shallow: only the view statistics are read */
    if (!(v.views.radius > 0)) {
        v.views.radius = 4.0f;
        v.views.elevation = 0.5f;
    }
    float e = v.views.elevation + 0.35f * (float)(k % 3 - 1);
    v.views.elevation = e < -1.4f ? -1.4f : e > 1.4f ? 1.4f : e;
    memset(cam, 0, sizeof *cam);
    nrf_orbit_camera(&v, k, n, w, h, cam);
}

/* Trilinear interpolation of the grid at p (clamped to the grid). */
static float grid_lerp(const float *v, int R, const float org[3], const float sp[3],
                       const float p[3]) {
    int i[3];
    float f[3];
    for (int a = 0; a < 3; a++) {
        float u = (p[a] - org[a]) / sp[a];
        u = u < 0 ? 0 : u > (float)(R - 1) ? (float)(R - 1) : u;
        i[a] = (int)u < R - 2 ? (int)u : R - 2;
        f[a] = u - (float)i[a];
    }
    size_t L = (size_t)R * R, b = (size_t)i[0] + (size_t)R * i[1] + L * i[2];
    float c00 = v[b] + f[0] * (v[b + 1] - v[b]);
    float c10 = v[b + R] + f[0] * (v[b + R + 1] - v[b + R]);
    float c01 = v[b + L] + f[0] * (v[b + L + 1] - v[b + L]);
    float c11 = v[b + L + R] + f[0] * (v[b + L + R + 1] - v[b + L + R]);
    float c0 = c00 + f[1] * (c10 - c00), c1 = c01 + f[1] * (c11 - c01);
    return c0 + f[2] * (c1 - c0);
}

typedef struct {
    float peak;
    int opaque;
} calib_ray;

static int cmp_peak_desc(const void *a, const void *b) {
    float x = ((const calib_ray *)a)->peak, y = ((const calib_ray *)b)->peak;
    return x > y ? -1 : x < y;
}

/* Chooses the iso-level (in grid value space) at which the surface reproduces the model's own
 * silhouettes: for the rays of NV small orbit views, a ray meets the surface {v >= iso} when
 * its peak value inside the box reaches iso, and the rendered opacity says whether it should
 * (> 1/2). The level maximising the IoU of the two ray sets is exact over the sorted peaks.
 * Opaque rays whose visible point lies outside the box are left out (the box may crop the
 * scene). Returns 0 when too few rays are opaque to decide. */
static int calibrate_iso(nrf_model *m, const float *val, int R, const float org[3],
                         const float sp[3], const float bb[6], float *iso, float *iou,
                         int *n_opaque, nrf_status *st) {
    enum { NV = 8 };
    int W = m->ops->preview_side > 0 ? m->ops->preview_side : 32;
    int w = W, h = W;
    if (m->views.w > 0 && m->views.h > 0)
        h = W * m->views.h / m->views.w > 0 ? W * m->views.h / m->views.w : 1;
    size_t n = (size_t)NV * w * h;
    float *o = malloc(sizeof(float) * 3 * n), *d = malloc(sizeof(float) * 3 * n);
    float *rgb = malloc(sizeof(float) * 3 * n), *dep = malloc(sizeof(float) * n);
    float *op = malloc(sizeof(float) * n);
    calib_ray *cr = malloc(sizeof(calib_ray) * n);
    int ok = 0;
    *st = NRF_OK;
    if (!o || !d || !rgb || !dep || !op || !cr) {
        *st = nrf_fail(NRF_ERR_NOMEM, "out of memory calibrating the threshold");
        goto done;
    }
    for (int k = 0; k < NV; k++) {
        nrf_camera cam;
        nrf_export_orbit_camera(m, k, NV, w, h, &cam);
        for (int y = 0; y < h; y++)
            for (int x = 0; x < w; x++) {
                size_t i = ((size_t)k * h + y) * w + x;
                nrf_camera_ray(&cam, (float)x + 0.5f, (float)y + 0.5f, o + 3 * i, d + 3 * i);
            }
    }
    const float black[3] = {0, 0, 0};
    *st = nrf_model_render(m, (int)n, o, d, black, rgb, dep, op);
    if (*st != NRF_OK) goto done;
    float step = 0.5f * fminf(sp[0], fminf(sp[1], sp[2]));
#pragma omp parallel for schedule(dynamic, 64)
    for (size_t r = 0; r < n; r++) {
        const float *ro = o + 3 * r, *rd = d + 3 * r;
        float t0 = 0, t1 = INFINITY;
        for (int a = 0; a < 3; a++) {
            float inv = 1.0f / rd[a];
            float ta = (bb[a] - ro[a]) * inv, tb = (bb[a + 3] - ro[a]) * inv;
            if (ta > tb) {
                float tmp = ta;
                ta = tb, tb = tmp;
            }
            t0 = fmaxf(t0, ta);
            t1 = fminf(t1, tb);
        }
        float peak = -INFINITY;
        for (float t = t0; t <= t1; t += step) {
            float p[3] = {ro[0] + t * rd[0], ro[1] + t * rd[1], ro[2] + t * rd[2]};
            peak = fmaxf(peak, grid_lerp(val, R, org, sp, p));
        }
        int opaque = op[r] > 0.5f;
        if (opaque) {
            float z = dep[r] / op[r];
            for (int a = 0; a < 3; a++) {
                float q = ro[a] + z * rd[a], pad = 2.0f * sp[a];
                if (q < bb[a] - pad || q > bb[a + 3] + pad) opaque = -1; /* cropped away */
            }
        }
        cr[r].peak = peak;
        cr[r].opaque = opaque;
    }
    size_t kept = 0;
    int P = 0;
    for (size_t r = 0; r < n; r++)
        if (cr[r].opaque >= 0) {
            P += cr[r].opaque;
            cr[kept++] = cr[r];
        }
    *n_opaque = P;
    if (P < 16) goto done;
    qsort(cr, kept, sizeof *cr, cmp_peak_desc);
    double best = -1;
    size_t best_k = 0;
    int inter = 0;
    for (size_t k = 0; k < kept; k++) {
        inter += cr[k].opaque;
        if (k + 1 < kept && cr[k + 1].peak == cr[k].peak) continue;
        double v = (double)inter / (double)(P + (int)(k + 1) - inter);
        if (v > best) best = v, best_k = k;
    }
    float hi = cr[best_k].peak, lo = best_k + 1 < kept ? cr[best_k + 1].peak : hi - 1.0f;
    if (!isfinite(hi)) goto done;
    if (!isfinite(lo)) lo = hi - 1.0f;
    *iso = 0.5f * (hi + lo);
    *iou = (float)best;
    ok = 1;
done:
    free(o), free(d), free(rgb), free(dep), free(op), free(cr);
    return ok;
}

/* The density method: marching cubes of the density grid at the (calibrated) threshold. The
 * smallest grid spacing goes to *cell. */
static nrf_status density_mesh(nrf_model *m, const nrf_mesh_opts *o, nrf_mesh *out,
                               nrf_mesh_info *info, float *cell) {
    int R = o->resolution;
    if (R < 2 || R > 1024) return nrf_fail(NRF_ERR_ARG, "resolution %d out of range [2, 1024]", R);
    const float *bb = o->use_bbox ? o->bbox : m->aabb;
    for (int a = 0; a < 3; a++)
        if (!(bb[a + 3] > bb[a]) || !isfinite(bb[a]) || !isfinite(bb[a + 3]))
            return nrf_fail(NRF_ERR_ARG, "bbox [%g %g %g, %g %g %g] is empty or not finite", bb[0],
                            bb[1], bb[2], bb[3], bb[4], bb[5]);
    int batch = o->batch > 0 ? o->batch : m->ops->query_batch;
    size_t N = (size_t)R * R * R;
    float *val = malloc(sizeof(float) * N);
    float *xyz = nrf_alloc(sizeof(float) * 3 * (size_t)batch);
    if (!val || !xyz) {
        free(val);
        nrf_free(xyz);
        return nrf_fail(NRF_ERR_NOMEM, "out of memory for a %d^3 density grid", R);
    }
    float sp[3], org[3];
    for (int a = 0; a < 3; a++) {
        org[a] = bb[a];
        sp[a] = (bb[a + 3] - bb[a]) / (float)(R - 1);
    }
    /* ngp: marching cubes on log density (the network's output, near linear across a cell) */
    int use_log = m->ops->log_density;
    const float floor_log = -50.0f;
    float smin = INFINITY, smax = 0;
    double t0 = nrf_now();
    int shown = 0;
    nrf_status s = NRF_OK;
    for (size_t i0 = 0; i0 < N && s == NRF_OK; i0 += (size_t)batch) {
        int cnt = N - i0 < (size_t)batch ? (int)(N - i0) : batch;
#pragma omp parallel for schedule(static)
        for (int q = 0; q < cnt; q++) {
            size_t idx = i0 + (size_t)q;
            size_t i = idx % (size_t)R, j = (idx / (size_t)R) % (size_t)R,
                   k = idx / ((size_t)R * R);
            xyz[3 * q] = org[0] + sp[0] * (float)i;
            xyz[3 * q + 1] = org[1] + sp[1] * (float)j;
            xyz[3 * q + 2] = org[2] + sp[2] * (float)k;
        }
        s = nrf_model_density(m, cnt, xyz, val + i0, batch);
        for (int q = 0; q < cnt && s == NRF_OK; q++) {
            float v = val[i0 + (size_t)q];
            if (v < smin) smin = v;
            if (v > smax) smax = v;
            if (use_log) val[i0 + (size_t)q] = v > 0 ? fmaxf(logf(v), floor_log) : floor_log;
        }
        /* progress only once sampling takes a while (quick failures stay one line) */
        if (o->progress && nrf_now() - t0 > 1.0) {
            nrf_progress(shown == 0 || i0 + (size_t)cnt == N, "mesh: density %d^3  %5.1f%%  %.1fs",
                         R, 100.0 * (double)(i0 + (size_t)cnt) / (double)N, nrf_now() - t0);
            shown = 1;
        }
    }
    if (shown) nrf_progress_end();
    nrf_free(xyz);
    if (s != NRF_OK) {
        free(val);
        return s;
    }
    /* the outermost layer is empty: the surface closes on the bbox */
    float empty = use_log ? floor_log : 0.0f;
    for (int k = 0; k < R; k++)
        for (int j = 0; j < R; j++)
            for (int i = 0; i < R; i++)
                if (i == 0 || j == 0 || k == 0 || i == R - 1 || j == R - 1 || k == R - 1)
                    val[(size_t)i + (size_t)R * ((size_t)j + (size_t)R * k)] = empty;
    info->density_min = smin;
    info->density_max = smax;
    float thr = o->threshold;
    if (!(thr > 0)) {
        float fixed = nrf_mesh_default_threshold(m), iso = 0, agree = 0;
        int n_op = 0;
        if (calibrate_iso(m, val, R, org, sp, bb, &iso, &agree, &n_op, &s)) {
            float t = use_log ? expf(iso) : iso;
            /* a safety net only: within a factor 1000 of the fixed level */
            thr = fminf(fmaxf(t, fixed * 1e-3f), fixed * 1e3f);
            info->calibrated = 1;
            info->calib_iou = agree;
        } else {
            thr = fixed;
        }
        info->calib_opaque = n_op;
        if (s != NRF_OK) {
            free(val);
            return s;
        }
    }
    info->threshold = thr;
    int dims[3] = {R, R, R};
    s = nrf_marching_cubes(out, val, dims, org, sp, use_log ? logf(thr) : thr);
    free(val);
    if (s != NRF_OK) return s;
    if (out->n_tris == 0) {
        nrf_mesh_free(out);
        return nrf_fail(NRF_ERR_STATE,
                        "no surface at density threshold %g (density in the bbox ranges %g to %g)",
                        thr, smin, smax);
    }
    *cell = fminf(sp[0], fminf(sp[1], sp[2]));
    return NRF_OK;
}

nrf_status nrf_export_mesh(nrf_model *m, const nrf_mesh_opts *o, nrf_mesh *out,
                           nrf_mesh_info *info) {
    memset(out, 0, sizeof *out);
    nrf_mesh_info dummy;
    if (!info) info = &dummy;
    memset(info, 0, sizeof *info);
    if (m->cfg.ndc)
        return nrf_fail(NRF_ERR_ARG,
                        "a model trained with NDC rays (forward-facing, LLFF's "
                        "default) has no metric surface to mesh: train it with --no-ndc");
    if (o->faces < 0) return nrf_fail(NRF_ERR_ARG, "--faces %d is negative", o->faces);
    if (o->texture_size && (o->texture_size < 16 || o->texture_size > 16384))
        return nrf_fail(NRF_ERR_ARG, "texture size %d out of range [16, 16384]", o->texture_size);
    /* the views that see the surface: the given ones, else the training cameras */
    const nrf_camera *cams = o->cams;
    int n_cams = o->n_cams;
    if (!cams || n_cams <= 0) cams = m->train_cams, n_cams = m->train_cams ? m->n_images : 0;
    int method = o->method;
    if (method == NRF_MESH_AUTO) method = m->cfg.contract ? NRF_MESH_TSDF : NRF_MESH_DENSITY;
    info->method = method;
    nrf_mesh_opts oo = *o;
    if (oo.resolution <= 0) oo.resolution = method == NRF_MESH_TSDF ? 256 : 320;
    o = &oo;
    info->resolution = oo.resolution;
    float cell = 0;
    nrf_status s;
    if (method == NRF_MESH_TSDF) {
        if (!cams)
            return nrf_fail(NRF_ERR_ARG, "the model records no training cameras for TSDF fusion "
                                         "(use --method density)");
        nrf_tsdf_opts to;
        memset(&to, 0, sizeof to);
        to.cams = cams, to.n_cams = n_cams;
        to.resolution = o->resolution;
        memcpy(to.bbox, o->use_bbox ? o->bbox : m->aabb, sizeof to.bbox);
        to.trunc = o->tsdf_trunc;
        to.downscale = o->tsdf_downscale;
        to.progress = o->progress;
        s = nrf_tsdf_mesh(m, &to, out);
        if (s != NRF_OK) return s;
        float ext = 0;
        for (int a = 0; a < 3; a++) ext = fmaxf(ext, to.bbox[a + 3] - to.bbox[a]);
        cell = ext / (float)(o->resolution - 1);
        if (out->n_tris == 0) {
            nrf_mesh_free(out);
            return nrf_fail(NRF_ERR_STATE,
                            "no surface in the fused depth of %d views inside the "
                            "box [%g %g %g, %g %g %g]",
                            n_cams, to.bbox[0], to.bbox[1], to.bbox[2], to.bbox[3], to.bbox[4],
                            to.bbox[5]);
        }
    } else {
        s = density_mesh(m, o, out, info, &cell);
        if (s != NRF_OK) return s;
    }
    info->mc_tris = out->n_tris;
    if (method == NRF_MESH_DENSITY && o->drop_hidden) {
        s = nrf_mesh_drop_hidden(m, out, cams, n_cams, 64, 2.0f * cell, &info->tris_hidden);
        if (s != NRF_OK) goto fail;
        if (out->n_tris == 0) {
            s = nrf_fail(NRF_ERR_STATE, "no view sees any of the surface's %d triangles",
                         info->mc_tris);
            goto fail;
        }
    }
    if (o->keep_components > 0 || o->min_component > 0) {
        s = nrf_mesh_keep_components(out, o->keep_components, o->min_component, &info->components,
                                     &info->components_kept, &info->tris_dropped);
        if (s != NRF_OK) goto fail;
    }
    if (o->faces > 0 && out->n_tris > o->faces) {
        s = nrf_mesh_simplify(out, o->faces);
        if (s != NRF_OK) goto fail;
        info->simplified_tris = out->n_tris;
    }
    if (!o->colors) return NRF_OK;
    nrf_color_opts co;
    memset(&co, 0, sizeof co);
    co.cams = cams, co.n_cams = n_cams;
    co.images = o->images;
    co.window = 2.0f * cell;
    co.tolerance = 2.0f * cell;
    co.batch = o->batch;
    co.progress = o->progress;
    nrf_color_info ci;
    if (o->texture_size > 0) {
        /* the texels' surface points need the mesh before the seams split it: occluders are the
         * same triangles either way */
        nrf_uv_info ui;
        s = nrf_mesh_uv_atlas(out, o->texture_size, 2, &ui);
        if (s != NRF_OK) goto fail;
        info->charts = ui.charts;
        info->atlas_fill = ui.fill;
        info->texels_per_unit = ui.texels_per_unit;
        nrf_texel_map tm;
        s = nrf_texel_map_build(out, 2, &tm);
        if (s != NRF_OK) goto fail;
        s = nrf_mesh_bake_texture(m, out, &tm, &co, &ci);
        size_t nk = tm.n_inside + tm.n_border;
        nrf_texel_map_free(&tm);
        if (s != NRF_OK) goto fail;
        info->tex_unseen = nk ? (float)((double)ci.unseen / (double)nk) : 0;
    } else {
        size_t nv = (size_t)out->n_verts;
        float *rgb = malloc(sizeof(float) * 3 * (nv ? nv : 1));
        out->rgb = malloc(3 * (nv ? nv : 1));
        if (!rgb || !out->rgb) {
            free(rgb);
            s = nrf_fail(NRF_ERR_NOMEM, "out of memory colouring %zu vertices", nv);
            goto fail;
        }
        s = nrf_surface_colors(m, out, &co, out->n_verts, out->pos, out->normal, rgb, &ci);
        if (s == NRF_OK)
            for (size_t i = 0; i < 3 * nv; i++) out->rgb[i] = to_u8(rgb[i]);
        free(rgb);
        if (s != NRF_OK) goto fail;
        info->tex_unseen = nv ? (float)((double)ci.unseen / (double)nv) : 0;
    }
    info->tex_views = ci.views;
    info->tex_diffuse = ci.diffuse;
    info->tex_images = ci.images;
    return NRF_OK;
fail:
    nrf_mesh_free(out);
    return s;
}
