/* Before the ranks of a job train together (core/dist.h): they must hold the same
 * configuration, dataset and starting model, or they would silently train on a mixture (or fail
 * with MPI's truncation errors). */
#ifndef NRF_TRAIN_AGREE_H
#define NRF_TRAIN_AGREE_H

#include "core/status.h"
#include "model/model.h"
#include "scene/dataset.h"

/* Every rank compares, in this order: the configuration (nrf_config_to_json, key by key; the
 * per-process "threads" left out), the training views (their number, then each view's image
 * name, size, intrinsics and distortion, and pose), the scene range (near, far, bounds), the
 * parameter count, the model's step and its parameters. When they differ, rank 0 prints one
 * line naming the first item that differs and the ranks ("nerfc train: ranks 0 (HOST) and 1
 * (HOST) differ in view 2 (r_2.png)'s pose"), and every rank returns NRF_ERR_ARG with
 * nrf_dist_quiet() set. A job of one returns NRF_OK at once, hashing nothing. */
nrf_status nrf_train_agree(const nrf_model *m, const nrf_dataset *ds);

#endif
