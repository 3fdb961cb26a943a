/* Camera refinement (nerfstudio's SO3xR3): a correction per training image, 6 parameters
 * (w, t) in the model's parameter block (params + m->cam_off, [n_images][6]), optimised with
 * the field by their own Adam group (learning rate cfg.camera_lr with a linear warm-up of
 * cfg.camera_warmup steps, decaying with the field's rate).
 *
 * Convention: the corrected camera-to-world is c2w' = c2w [exp(w) | t], the correction in the
 * camera's own frame: R' = R exp([w]x) (w a rotation vector, about the camera centre) and
 * centre o' = o + R t. A ray of camera-space unit direction u has o' and d' = R' u.
 *
 * Gradients: with dL/do' and dL/dd' of a ray (from the model: nrf_ray_batch d_o, d_d),
 * dL/dt = R^T dL/do' and dL/dw = J_r(w)^T (u x R'^T dL/dd'), J_r the right Jacobian of SO(3)
 * (exp(w + e) = exp(w) exp(J_r(w) e) to first order). Rays are reduced per image in ray order
 * (deterministic, independent of the thread count). Everything here works on image indices
 * only: every data format. */
#ifndef NRF_TRAIN_CAMERAS_H
#define NRF_TRAIN_CAMERAS_H

#include "model/model.h"
#include "scene/camera.h"

#define NRF_CAM_PARAMS 6

/* R = exp([w]x) (Rodrigues), row-major 3x3. */
void nrf_so3_exp(const double w[3], double R[9]);
/* The right Jacobian J_r(w), row-major 3x3. */
void nrf_so3_right_jacobian(const double w[3], double J[9]);
/* The rotation vector of R (inverse of nrf_so3_exp, |w| <= pi). */
void nrf_so3_log(const double R[9], double w[3]);

/* out = c2w [exp(w) | t] (corr = w0 w1 w2 t0 t1 t2). out may alias c2w. */
void nrf_cameras_apply(const float c2w[12], const float corr[6], float out[12]);

/* The corrected cameras of every training image: cams[k] of m->train_cams with corrections
 * applied (copied as they are when the model has none). */
void nrf_cameras_corrected(const nrf_model *m, nrf_camera *cams);

/* Adds dL/d(corrections) to m->grads for n rays of images cam[i] whose corrected rays had
 * direction d [n][3] (world, unit) and gradients d_o, d_d [n][3]; corrected: the cameras of
 * nrf_cameras_corrected. scratch: 6 doubles per image. */
void nrf_cameras_backward(nrf_model *m, const nrf_camera *corrected, int n, const int *cam,
                          const float *d, const float *d_o, const float *d_d, double *scratch);

/* The learning rate of the corrections when the field's is lr (at the step m->step):
 * cfg.camera_lr, rising linearly over the first cfg.camera_warmup steps, and following the
 * field's schedule (held, then decaying 10x; the trainer's rollback factor included):
 * camera_lr * warm-up * lr / cfg.lr. Measured on test_cameras' noisy scene, this beat an
 * exponential decay to 1/100 (nerfstudio's 6e-4 -> 6e-6) over runs of a few hundred steps. */
double nrf_cameras_lr(const nrf_model *m, double lr);

/* Coarse-to-fine over the hash levels (cfg.camera_barf = B > 0, with camera refinement): the
 * window alpha at training progress p in [0, 1] rises linearly from 1 (the coarsest level) to
 * the number of levels over p in [0, B]; 0 (off) afterwards and without it. */
double nrf_cameras_window(const nrf_model *m, double progress);

/* The refined training poses (or the recorded ones without refinement) as a transforms.json
 * file at path (atomic), in the dataset's input frame (the model's scene frame undone).
 * Fails when the model has no recorded training cameras. */
nrf_status nrf_cameras_export(const nrf_model *m, const char *path);

#endif
