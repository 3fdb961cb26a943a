/* Camera refinement: SO3xR3 corrections of the training poses (train/cameras.h). */
#include "train/cameras.h"

#include "core/fs.h"
#include "scene/frame.h"
#include "scene/transforms.h"

#include <cjson/cJSON.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

/* K = [w]x and the two coefficients of exp: R = I + a K + b K^2. */
static void so3_coef(const double w[3], double *a, double *b, double *c) {
    double t2 = w[0] * w[0] + w[1] * w[1] + w[2] * w[2], t = sqrt(t2);
    if (t < 1e-4) { /* series: sin t / t, (1 - cos t) / t^2, (t - sin t) / t^3 */
        *a = 1.0 - t2 / 6.0;
        *b = 0.5 - t2 / 24.0;
        *c = 1.0 / 6.0 - t2 / 120.0;
    } else {
        *a = sin(t) / t;
        *b = (1.0 - cos(t)) / t2;
        *c = (t - sin(t)) / (t2 * t);
    }
}

static void skew(const double w[3], double K[9]) {
    K[0] = 0, K[1] = -w[2], K[2] = w[1];
    K[3] = w[2], K[4] = 0, K[5] = -w[0];
    K[6] = -w[1], K[7] = w[0], K[8] = 0;
}

static void mat3_mul(const double A[9], const double B[9], double C[9]) {
    double o[9];
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            o[i * 3 + j] = A[i * 3] * B[j] + A[i * 3 + 1] * B[3 + j] + A[i * 3 + 2] * B[6 + j];
    memcpy(C, o, sizeof o);
}

void nrf_so3_exp(const double w[3], double R[9]) {
    double a, b, c, K[9], K2[9];
    so3_coef(w, &a, &b, &c);
    skew(w, K);
    mat3_mul(K, K, K2);
    for (int i = 0; i < 9; i++) R[i] = (i % 4 == 0 ? 1.0 : 0.0) + a * K[i] + b * K2[i];
}

void nrf_so3_right_jacobian(const double w[3], double J[9]) {
    double a, b, c, K[9], K2[9];
    so3_coef(w, &a, &b, &c);
    skew(w, K);
    mat3_mul(K, K, K2);
    for (int i = 0; i < 9; i++) J[i] = (i % 4 == 0 ? 1.0 : 0.0) - b * K[i] + c * K2[i];
}

void nrf_so3_log(const double R[9], double w[3]) {
    double tr = R[0] + R[4] + R[8], ct = 0.5 * (tr - 1.0);
    if (ct > 1) ct = 1;
    if (ct < -1) ct = -1;
    double t = acos(ct);
    double v[3] = {R[7] - R[5], R[2] - R[6], R[3] - R[1]}; /* 2 sin(t) axis */
    if (t < 1e-6) {
        for (int k = 0; k < 3; k++) w[k] = 0.5 * v[k];
        return;
    }
    if (M_PI - t < 1e-3) { /* near pi: the axis from the diagonal of R + I */
        int i = R[0] >= R[4] && R[0] >= R[8] ? 0 : R[4] >= R[8] ? 1 : 2;
        double ax[3];
        ax[i] = sqrt(fmax(0.5 * (R[i * 4] + 1.0), 0.0));
        for (int k = 0; k < 3; k++)
            if (k != i) ax[k] = (R[k * 3 + i] + R[i * 3 + k]) / (4.0 * ax[i]);
        double sgn = ax[0] * v[0] + ax[1] * v[1] + ax[2] * v[2] < 0 ? -1.0 : 1.0;
        for (int k = 0; k < 3; k++) w[k] = sgn * t * ax[k];
        return;
    }
    double s = t / (2.0 * sin(t));
    for (int k = 0; k < 3; k++) w[k] = s * v[k];
}

void nrf_cameras_apply(const float c2w[12], const float corr[6], float out[12]) {
    double w[3] = {corr[0], corr[1], corr[2]}, E[9], R[9], o[3];
    nrf_so3_exp(w, E);
    for (int r = 0; r < 3; r++) {
        for (int c = 0; c < 3; c++) R[r * 3 + c] = c2w[r * 4 + c];
        o[r] = c2w[r * 4 + 3];
    }
    double Rn[9];
    mat3_mul(R, E, Rn);
    for (int r = 0; r < 3; r++) {
        double c = o[r];
        for (int k = 0; k < 3; k++) c += R[r * 3 + k] * corr[3 + k];
        for (int k = 0; k < 3; k++) out[r * 4 + k] = (float)Rn[r * 3 + k];
        out[r * 4 + 3] = (float)c;
    }
}

void nrf_cameras_corrected(const nrf_model *m, nrf_camera *cams) {
    memcpy(cams, m->train_cams, sizeof(nrf_camera) * (size_t)m->n_images);
    if (m->cam_off >= m->n_params) return;
    for (int k = 0; k < m->n_images; k++)
        nrf_cameras_apply(m->train_cams[k].c2w, m->params + m->cam_off + NRF_CAM_PARAMS * (size_t)k,
                          cams[k].c2w);
}

void nrf_cameras_backward(nrf_model *m, const nrf_camera *corrected, int n, const int *cam,
                          const float *d, const float *d_o, const float *d_d, double *scratch) {
    if (m->cam_off >= m->n_params) return;
    int N = m->n_images;
    memset(scratch, 0, sizeof(double) * NRF_CAM_PARAMS * (size_t)N);
    /* per image, rays in order: A = sum u x (R'^T dL/dd'), G = sum dL/do' */
    for (int i = 0; i < n; i++) {
        int k = cam[i];
        if (k < 0 || k >= N) continue;
        const float *R = corrected[k].c2w; /* R' */
        double u[3], g[3];
        for (int c = 0; c < 3; c++) {
            u[c] = (double)R[c] * d[3 * i] + (double)R[4 + c] * d[3 * i + 1] +
                   (double)R[8 + c] * d[3 * i + 2];
            g[c] = (double)R[c] * d_d[3 * i] + (double)R[4 + c] * d_d[3 * i + 1] +
                   (double)R[8 + c] * d_d[3 * i + 2];
        }
        double *s = scratch + NRF_CAM_PARAMS * (size_t)k;
        s[0] += u[1] * g[2] - u[2] * g[1];
        s[1] += u[2] * g[0] - u[0] * g[2];
        s[2] += u[0] * g[1] - u[1] * g[0];
        for (int c = 0; c < 3; c++) s[3 + c] += d_o[3 * i + c];
    }
    for (int k = 0; k < N; k++) {
        const double *s = scratch + NRF_CAM_PARAMS * (size_t)k;
        if (s[0] == 0 && s[1] == 0 && s[2] == 0 && s[3] == 0 && s[4] == 0 && s[5] == 0) continue;
        float *gp = m->grads + m->cam_off + NRF_CAM_PARAMS * (size_t)k;
        const float *p = m->params + m->cam_off + NRF_CAM_PARAMS * (size_t)k;
        double w[3] = {p[0], p[1], p[2]}, J[9];
        nrf_so3_right_jacobian(w, J);
        const float *R = m->train_cams[k].c2w; /* the uncorrected rotation: o' = o + R t */
        for (int c = 0; c < 3; c++) {
            gp[c] += (float)(J[c] * s[0] + J[3 + c] * s[1] + J[6 + c] * s[2]);
            gp[3 + c] += (float)(R[c] * s[3] + R[4 + c] * s[4] + R[8 + c] * s[5]);
        }
    }
}

double nrf_cameras_lr(const nrf_model *m, double lr) {
    const nrf_config *c = &m->cfg;
    double warm = c->camera_warmup > 0 ? (double)m->step / c->camera_warmup : 1.0;
    if (warm > 1) warm = 1;
    return c->camera_lr * warm * (c->lr > 0 ? lr / c->lr : 1.0);
}

double nrf_cameras_window(const nrf_model *m, double progress) {
    const nrf_config *c = &m->cfg;
    if (!c->optimize_cameras || !(c->camera_barf > 0) || progress >= c->camera_barf) return 0.0;
    double p = progress > 0 ? progress / c->camera_barf : 0.0;
    return 1.0 + (c->levels - 1) * p;
}

nrf_status nrf_cameras_export(const nrf_model *m, const char *path) {
    if (!m->train_cams || m->n_images < 1)
        return nrf_fail(NRF_ERR_STATE,
                        "the model has no recorded training cameras (written before they were "
                        "stored, or not trained by nerfc train)");
    nrf_camera *cams = malloc(sizeof(nrf_camera) * (size_t)m->n_images);
    if (!cams) return nrf_fail(NRF_ERR_NOMEM, "out of memory");
    nrf_cameras_corrected(m, cams);
    float inv[12];
    nrf_frame_inverse(m->frame, inv); /* model -> input */
    cJSON *root = cJSON_CreateObject();
    if (!root) {
        free(cams);
        return nrf_fail(NRF_ERR_NOMEM, "out of memory");
    }
    cJSON_AddBoolToObject(root, "refined", m->cam_off < m->n_params);
    cJSON_AddNumberToObject(root, "downscale", m->cfg.downscale > 0 ? m->cfg.downscale : 1);
    cJSON *frames = cJSON_AddArrayToObject(root, "frames");
    for (int i = 0; i < m->n_images; i++) {
        const nrf_camera *c = &cams[i];
        float p[12];
        memcpy(p, c->c2w, sizeof p);
        nrf_frame_pose(inv, p);
        nrf_frame f;
        memset(&f, 0, sizeof f);
        for (int k = 0; k < 12; k++) f.c2w[k] = p[k];
        f.c2w[15] = 1.0;
        f.fx = c->fx, f.fy = c->fy, f.cx = c->cx, f.cy = c->cy;
        f.w = c->w, f.h = c->h, f.model = c->model;
        for (int k = 0; k < 4; k++) f.k[k] = c->k[k];
        f.p[0] = c->p[0], f.p[1] = c->p[1];
        cJSON *o = cJSON_CreateObject();
        cJSON_AddNumberToObject(o, "image", i); /* index in the training split */
        nrf_transforms_add_camera(o, &f);
        cJSON_AddItemToArray(frames, o);
    }
    free(cams);
    char *txt = cJSON_Print(root);
    cJSON_Delete(root);
    if (!txt) return nrf_fail(NRF_ERR_NOMEM, "out of memory");
    nrf_status s = nrf_write_file_atomic(path, txt, strlen(txt));
    free(txt);
    return s;
}
