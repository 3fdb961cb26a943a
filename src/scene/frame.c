/* Similarities of the scene frame (scene/frame.h). */
#include "scene/frame.h"

#include "core/fs.h"
#include "scene/camera.h"

#include <cjson/cJSON.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

void nrf_frame_identity(float f[12]) {
    for (int i = 0; i < 12; i++) f[i] = (i % 5 == 0) ? 1.0f : 0.0f;
}

double nrf_frame_scale(const float f[12]) {
    double det = (double)f[0] * ((double)f[5] * f[10] - (double)f[6] * f[9]) -
                 (double)f[1] * ((double)f[4] * f[10] - (double)f[6] * f[8]) +
                 (double)f[2] * ((double)f[4] * f[9] - (double)f[5] * f[8]);
    return det > 0 ? cbrt(det) : 0.0;
}

nrf_status nrf_frame_check(const float f[12]) {
    for (int i = 0; i < 12; i++)
        if (!isfinite(f[i]) || fabsf(f[i]) > 1e30f)
            return nrf_fail(NRF_ERR_FORMAT, "the scene frame has a non-finite value");
    double s = nrf_frame_scale(f);
    if (!(s > 1e-12 && s < 1e12))
        return nrf_fail(NRF_ERR_FORMAT, "the scene frame is not a similarity (scale %g)", s);
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) {
            double dot = 0;
            for (int k = 0; k < 3; k++) dot += (double)f[i * 4 + k] * f[j * 4 + k];
            if (fabs(dot / (s * s) - (i == j)) > 1e-4)
                return nrf_fail(NRF_ERR_FORMAT,
                                "the scene frame is not a similarity (rotation not orthonormal)");
        }
    return NRF_OK;
}

void nrf_frame_inverse(const float f[12], float inv[12]) {
    double s = nrf_frame_scale(f), s2 = s > 0 ? s * s : 1;
    float out[12];
    /* (s R)^-1 = R^T / s = (s R)^T / s^2 */
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) out[i * 4 + j] = (float)(f[j * 4 + i] / s2);
    for (int i = 0; i < 3; i++) {
        double t = 0;
        for (int k = 0; k < 3; k++) t -= (double)out[i * 4 + k] * f[k * 4 + 3];
        out[i * 4 + 3] = (float)t;
    }
    memcpy(inv, out, sizeof out);
}

void nrf_frame_compose(const float a[12], const float b[12], float out[12]) {
    float o[12];
    for (int i = 0; i < 3; i++) {
        for (int j = 0; j < 4; j++) {
            double v = j == 3 ? a[i * 4 + 3] : 0.0;
            for (int k = 0; k < 3; k++) v += (double)a[i * 4 + k] * b[k * 4 + j];
            o[i * 4 + j] = (float)v;
        }
    }
    memcpy(out, o, sizeof o);
}

void nrf_frame_point(const float f[12], float p[3]) {
    double q[3];
    for (int i = 0; i < 3; i++)
        q[i] = (double)f[i * 4] * p[0] + (double)f[i * 4 + 1] * p[1] + (double)f[i * 4 + 2] * p[2] +
               f[i * 4 + 3];
    for (int i = 0; i < 3; i++) p[i] = (float)q[i];
}

void nrf_frame_dir(const float f[12], float d[3]) {
    double s = nrf_frame_scale(f), q[3];
    if (!(s > 0)) return;
    for (int i = 0; i < 3; i++)
        q[i] =
            ((double)f[i * 4] * d[0] + (double)f[i * 4 + 1] * d[1] + (double)f[i * 4 + 2] * d[2]) /
            s;
    for (int i = 0; i < 3; i++) d[i] = (float)q[i];
}

void nrf_frame_pose(const float f[12], float c2w[12]) {
    for (int c = 0; c < 3; c++) { /* the camera's axes */
        float ax[3] = {c2w[c], c2w[4 + c], c2w[8 + c]};
        nrf_frame_dir(f, ax);
        for (int r = 0; r < 3; r++) c2w[r * 4 + c] = ax[r];
    }
    float o[3] = {c2w[3], c2w[7], c2w[11]};
    nrf_frame_point(f, o);
    c2w[3] = o[0], c2w[7] = o[1], c2w[11] = o[2];
}

nrf_status nrf_dataparser_read(const char *path, float f[12]) {
    cJSON *root = NULL;
    NRF_TRY(nrf_read_json(path, 1 << 20, &root));
    nrf_status s = NRF_OK;
    cJSON *tr = cJSON_GetObjectItemCaseSensitive(root, "transform");
    cJSON *sc = cJSON_GetObjectItemCaseSensitive(root, "scale");
    int rows = cJSON_IsArray(tr) ? cJSON_GetArraySize(tr) : 0;
    double m[16] = {0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1};
    if (!cJSON_IsObject(root))
        s = nrf_fail(NRF_ERR_FORMAT, "%s: top level is not a JSON object", path);
    else if (rows != 3 && rows != 4)
        s = nrf_fail(NRF_ERR_FORMAT, "%s: \"transform\" is not a 3x4 or 4x4 array of rows", path);
    else if (!cJSON_IsNumber(sc) || !(sc->valuedouble > 0) || !isfinite(sc->valuedouble) ||
             sc->valuedouble > 1e12)
        s = nrf_fail(NRF_ERR_FORMAT, "%s: \"scale\" is not a positive number", path);
    for (int r = 0; s == NRF_OK && r < rows; r++) {
        cJSON *row = cJSON_GetArrayItem(tr, r);
        if (!cJSON_IsArray(row) || cJSON_GetArraySize(row) != 4) {
            s = nrf_fail(NRF_ERR_FORMAT, "%s: \"transform\" row %d is not 4 numbers", path, r);
            break;
        }
        for (int c = 0; c < 4 && s == NRF_OK; c++) {
            cJSON *v = cJSON_GetArrayItem(row, c);
            if (!cJSON_IsNumber(v) || !isfinite(v->valuedouble) || fabs(v->valuedouble) > 1e12)
                s = nrf_fail(NRF_ERR_FORMAT, "%s: \"transform\" row %d has a non-number", path, r);
            else
                m[r * 4 + c] = v->valuedouble;
        }
    }
    if (s == NRF_OK && nrf_check_rigid(m, 1e-3) != NRF_OK)
        s = nrf_fail_prefix(NRF_ERR_FORMAT, "%s: \"transform\"", path);
    if (s == NRF_OK)
        for (int i = 0; i < 12; i++) f[i] = (float)(sc->valuedouble * m[i]);
    cJSON_Delete(root);
    return s;
}
