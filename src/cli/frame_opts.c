/* The scene frame in the commands: dataset cameras are brought into a model's stored frame, and
 * what a user sees or gives (camera paths, meshes, points, info) is in the dataset's own
 * coordinates unless --frame model (scene/frame.h). */
#include "cli/cli.h"

#include "core/log.h"
#include "scene/frame.h"

#include <string.h>

void nrf_cli_use_frame(const nrf_model *m, const char *model_path, nrf_load_opts *lo) {
    if (m->has_frame) {
        lo->frame = m->frame;
        return;
    }
    lo->frame = NULL;
    nrf_log("warning: %s stores no scene frame (written by an earlier nerfc): the frame is "
            "derived again from the dataset, which matches training only if its images and "
            "poses are unchanged",
            model_path);
}

void nrf_cli_model_load_opts(const nrf_model *m, const char *model_path, const char *split,
                             int downscale, nrf_load_opts *lo) {
    nrf_load_opts_default(lo);
    lo->split = split;
    lo->downscale = downscale > 0 ? downscale : m->cfg.downscale > 0 ? m->cfg.downscale : 1;
    lo->near = m->near;
    lo->far = m->far;
    nrf_cli_load_opts(&m->cfg, lo);
    nrf_cli_use_frame(m, model_path, lo);
}

void nrf_cli_mesh_to_input(const nrf_model *m, nrf_mesh *mesh) {
    float inv[12];
    nrf_frame_inverse(m->frame, inv);
    for (int v = 0; v < mesh->n_verts; v++) {
        nrf_frame_point(inv, mesh->pos + 3 * (size_t)v);
        if (mesh->normal) nrf_frame_dir(inv, mesh->normal + 3 * (size_t)v);
    }
}

void nrf_cli_box_to_model(const nrf_model *m, float bb[6]) {
    float lo[3] = {1e30f, 1e30f, 1e30f}, hi[3] = {-1e30f, -1e30f, -1e30f};
    for (int c = 0; c < 8; c++) {
        float p[3] = {bb[(c & 1) ? 3 : 0], bb[(c & 2) ? 4 : 1], bb[(c & 4) ? 5 : 2]};
        nrf_frame_point(m->frame, p);
        for (int k = 0; k < 3; k++) lo[k] = p[k] < lo[k] ? p[k] : lo[k];
        for (int k = 0; k < 3; k++) hi[k] = p[k] > hi[k] ? p[k] : hi[k];
    }
    for (int k = 0; k < 3; k++) bb[k] = lo[k], bb[k + 3] = hi[k];
}
