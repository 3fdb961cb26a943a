/* glTF 2.0 (Khronos, https://registry.khronos.org/glTF/specs/2.0/glTF-2.0.html) writer for
 * meshes: binary .glb (one file: JSON + buffer + PNG) or .gltf (JSON beside NAME.bin and
 * NAME.png).
 *
 * Axes: glTF is right-handed with +y up. The mesh comes in the dataset's coordinates with an up
 * direction `up` (NULL: +z, as in Blender, instant-ngp and nerfstudio data); every position and
 * normal is turned by the smallest rotation that takes `up` to +z, then by -90 degrees about x:
 * (x, y, z) -> (x, z, -y). For up = +z that is the second step alone. Units: one unit of the data
 * is written as one metre (glTF's unit), unscaled; the origin stays the data's.
 *
 * Contents: one node, one mesh, one triangle primitive (POINTS for a cloud) with POSITION (with
 * min / max), NORMAL, TEXCOORD_0 and a baseColor texture (PNG, sRGB, linear-mipmap filtering,
 * clamped) on an unlit material (KHR_materials_unlit: the texture is the colour the field shows,
 * lighting already in it; viewers without the extension fall back to a rough, non-metallic PBR
 * material), double-sided; without a texture, the vertex colours as COLOR_0 (linear, as glTF
 * defines it). Indices are unsigned 32-bit. Atomic, each file; the .gltf last. */
#ifndef NRF_EXPORT_GLTF_H
#define NRF_EXPORT_GLTF_H

#include "export/mesh.h"

#include <stddef.h>
#include <stdint.h>

/* binary: 1 .glb, 0 .gltf + .bin + .png; up: unit or NULL (+z) */
nrf_status nrf_mesh_write_gltf(const nrf_mesh *m, const char *path, int binary, const float *up);

/* The rotation of positions and normals that nrf_mesh_write_gltf applies (row-major 3x3). */
void nrf_gltf_axes(const float *up, float rot[9]);

/* An 8-bit RGB (c = 3) or RGBA (c = 4) PNG in memory: *out malloc'ed [*n]. */
nrf_status nrf_png_encode(const uint8_t *pixels, int w, int h, int c, uint8_t **out, size_t *n);

#endif
