#include "scene/camera.h"

#include <math.h>

nrf_status nrf_check_rigid(const double m[16], double tol) {
    for (int i = 0; i < 16; i++)
        if (!isfinite(m[i])) return nrf_fail(NRF_ERR_FORMAT, "pose has a non-finite entry");
    if (fabs(m[12]) > tol || fabs(m[13]) > tol || fabs(m[14]) > tol || fabs(m[15] - 1.0) > tol)
        return nrf_fail(NRF_ERR_FORMAT, "pose's last row is not 0 0 0 1");
    for (int a = 0; a < 3; a++)
        for (int b = 0; b < 3; b++) {
            double dot = 0;
            for (int r = 0; r < 3; r++) dot += m[r * 4 + a] * m[r * 4 + b];
            if (fabs(dot - (a == b ? 1.0 : 0.0)) > tol)
                return nrf_fail(NRF_ERR_FORMAT,
                                "pose is not rigid (rotation columns %d,%d have dot %.4f)", a, b,
                                dot);
        }
    double det = m[0] * (m[5] * m[10] - m[6] * m[9]) - m[1] * (m[4] * m[10] - m[6] * m[8]) +
                 m[2] * (m[4] * m[9] - m[5] * m[8]);
    if (det < 0) return nrf_fail(NRF_ERR_FORMAT, "pose is a reflection (det %.4f)", det);
    return NRF_OK;
}

void nrf_camera_look_at(nrf_camera *c, const float eye[3], const float target[3],
                        const float up[3]) {
    float z[3] = {eye[0] - target[0], eye[1] - target[1], eye[2] - target[2]}; /* back */
    float n = sqrtf(z[0] * z[0] + z[1] * z[1] + z[2] * z[2]);
    for (int i = 0; i < 3; i++) z[i] /= n;
    float x[3] = {up[1] * z[2] - up[2] * z[1], up[2] * z[0] - up[0] * z[2],
                  up[0] * z[1] - up[1] * z[0]};
    n = sqrtf(x[0] * x[0] + x[1] * x[1] + x[2] * x[2]);
    for (int i = 0; i < 3; i++) x[i] /= n;
    float y[3] = {z[1] * x[2] - z[2] * x[1], z[2] * x[0] - z[0] * x[2], z[0] * x[1] - z[1] * x[0]};
    c->model = 0;
    c->k[0] = c->k[1] = c->k[2] = c->k[3] = c->p[0] = c->p[1] = 0;
    for (int r = 0; r < 3; r++) {
        c->c2w[r * 4 + 0] = x[r];
        c->c2w[r * 4 + 1] = y[r];
        c->c2w[r * 4 + 2] = z[r];
        c->c2w[r * 4 + 3] = eye[r];
    }
}

void nrf_camera_undistort(const nrf_camera *c, float *px, float *py) {
    double xd = *px, yd = *py, k1 = c->k[0], k2 = c->k[1], k3 = c->k[2], k4 = c->k[3];
    if (c->model == 2) {
        /* equidistant fisheye: theta_d = theta (1 + k1 theta^2 + ... + k4 theta^8) */
        double rd = sqrt(xd * xd + yd * yd);
        if (rd < 1e-12) return;
        double th = rd;
        for (int it = 0; it < 20; it++) {
            double t2 = th * th;
            double f = th * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)))) - rd;
            double df = 1 + t2 * (3 * k1 + t2 * (5 * k2 + t2 * (7 * k3 + t2 * 9 * k4)));
            double step = df != 0 ? f / df : 0;
            th -= step;
            if (fabs(step) < 1e-12) break;
        }
        if (!(th > 0) || th >= 1.5707) th = th > 0 ? 1.5707 : 0;
        double s = tan(th) / rd;
        *px = (float)(xd * s);
        *py = (float)(yd * s);
        return;
    }
    double p1 = c->p[0], p2 = c->p[1], x = xd, y = yd;
    for (int it = 0; it < 20; it++) {
        double r2 = x * x + y * y;
        double rad = 1 + r2 * (k1 + r2 * (k2 + r2 * k3));
        double dx = 2 * p1 * x * y + p2 * (r2 + 2 * x * x);
        double dy = p1 * (r2 + 2 * y * y) + 2 * p2 * x * y;
        if (!(rad > 0)) break;
        double nx = (xd - dx) / rad, ny = (yd - dy) / rad;
        double ch = fabs(nx - x) + fabs(ny - y);
        x = nx, y = ny;
        if (ch < 1e-10) break;
    }
    *px = (float)x;
    *py = (float)y;
}

int nrf_camera_project(const nrf_camera *c, const float p[3], float *px, float *py) {
    const float *m = c->c2w;
    float q[3] = {p[0] - m[3], p[1] - m[7], p[2] - m[11]};
    float xg = m[0] * q[0] + m[4] * q[1] + m[8] * q[2];
    float yg = m[1] * q[0] + m[5] * q[1] + m[9] * q[2];
    float zg = m[2] * q[0] + m[6] * q[1] + m[10] * q[2];
    if (!(-zg > 1e-6f)) return 0;
    double x = xg / -zg, y = -yg / -zg; /* OpenCV: x right, y down */
    if (c->model == 1) {
        double r2 = x * x + y * y, rad = 1 + r2 * (c->k[0] + r2 * (c->k[1] + r2 * c->k[2]));
        double xd = x * rad + 2 * c->p[0] * x * y + c->p[1] * (r2 + 2 * x * x);
        double yd = y * rad + c->p[0] * (r2 + 2 * y * y) + 2 * c->p[1] * x * y;
        x = xd, y = yd;
    } else if (c->model == 2) {
        double r = sqrt(x * x + y * y);
        if (r > 1e-12) {
            double th = atan(r), t2 = th * th;
            double thd = th * (1 + t2 * (c->k[0] + t2 * (c->k[1] + t2 * (c->k[2] + t2 * c->k[3]))));
            x *= thd / r, y *= thd / r;
        }
    }
    *px = (float)(c->fx * x + c->cx);
    *py = (float)(c->fy * y + c->cy);
    return *px >= 0 && *py >= 0 && *px < (float)c->w && *py < (float)c->h;
}
