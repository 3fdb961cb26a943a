/* Camera paths for `nerfc render`: orbits, LLFF-style spirals built from training poses, smooth
 * paths through given cameras, and nerfstudio camera_path.json files. Pure functions that fill
 * arrays of nrf_camera; every generated camera is pinhole (model 0), rigid, and in the
 * OpenGL camera-to-world convention of docs/conventions.md (looks down its local -z, +y up).
 * Intrinsics (w, h, fx, fy, cx, cy) come from a template camera `intr`. */
#ifndef NRF_MODEL_PATHS_H
#define NRF_MODEL_PATHS_H

#include "scene/camera.h"

/* Camera k of n on a circle around the world +z axis through the origin: at distance `radius`
 * from the origin and `elevation` radians above the xy plane, azimuth 2 pi k / n from +x,
 * looking at the origin with world up +z. */
void nrf_path_orbit(int k, int n, float radius, float elevation, const nrf_camera *intr,
                    nrf_camera *cam);

/* The average pose of n cameras as LLFF computes it (poses_avg): centre = mean camera centre,
 * back axis z = normalised sum of the cameras' z axes, x = up x z with up = sum of the y axes
 * (an arbitrary perpendicular when that is degenerate), y = z x x. Row-major 3x4. */
void nrf_path_mean_pose(const nrf_camera *cams, int n, float c2w[12]);

/* The point nearest to all optical axes (least squares, lightly regularised towards the origin
 * so parallel axes stay well posed). */
void nrf_path_focus(const nrf_camera *cams, int n, float p[3]);

/* LLFF-style spiral (render_path_spiral) of n frames built from n_train training poses: around
 * their mean pose, radii per axis of the mean pose's frame = the 90th percentile of the |offset|
 * of the camera centres from their mean, `rotations` turns (2 in `nerfc render`) with the depth
 * axis at half the rate, every frame looking at the focus point (nrf_path_focus; a point on the
 * mean axis when that lies behind the mean camera) with the normalised sum of the cameras' y axes
 * as up (LLFF's choice).
 * Fails (NRF_ERR_ARG) when n_train < 1 or n < 1. */
nrf_status nrf_path_spiral(const nrf_camera *train, int n_train, int n, float rotations,
                           const nrf_camera *intr, nrf_camera *out);

/* Spiral without training poses, from a model's view statistics only: around the orbit camera
 * at azimuth 0 (radius, elevation in radians), radii 0.15, 0.15 and 0.05 times the radius,
 * looking at the origin with world up +z. */
void nrf_path_spiral_from_stats(float radius, float elevation, int n, float rotations,
                                const nrf_camera *intr, nrf_camera *out);

/* n frames through the keyframes keys[0..n_keys) in order, frame i at keyframe time
 * i (n_keys - 1) / (n - 1): positions on a centripetal Catmull-Rom spline (mirrored end
 * points), rotations by quaternion slerp between neighbouring keyframes, intrinsics linearly
 * interpolated (sizes of keys[0]). Frame i equals keyframe k whenever that time is k, so the
 * first and last frames are the first and last keyframes. Fails when n_keys < 1 or n < 1. */
nrf_status nrf_path_interpolate(const nrf_camera *keys, int n_keys, int n, nrf_camera *out);

/* Rescales intrinsics to w x h (w or h <= 0: from the other side keeping the aspect ratio, or
 * the camera's own size when both are <= 0). */
void nrf_camera_resize(nrf_camera *cam, int w, int h);

/* Rotation (row-major 3x3) <-> unit quaternion (w, x, y, z), and slerp along the shorter arc. */
void nrf_quat_from_matrix(const double r[9], double q[4]);
void nrf_quat_to_matrix(const double q[4], double r[9]);
void nrf_quat_slerp(const double a[4], const double b[4], double t, double out[4]);

/* A nerfstudio camera_path.json (as written by the nerfstudio viewer's render panel). */
typedef struct {
    int n;            /* entries of "camera_path" */
    nrf_camera *cams; /* n cameras of render_width x render_height */
    int w, h;         /* render_width, render_height */
    double fps;       /* "fps", 0 when absent */
    double seconds;   /* "seconds", 0 when absent */
} nrf_camera_path;

/* Reads every entry of "camera_path": "camera_to_world" (16 numbers row-major, a 4x4 nested
 * array, or 3x4 of either form; must be rigid), "fov" (vertical, degrees) and "aspect" (w/h).
 * The image size is "render_width" x "render_height"; a missing side follows from the other and
 * the first entry's aspect, and def_w x def_h is used when both are missing. fy = fx =
 * 0.5 h / tan(fov / 2), principal point at the image centre. Errors name the file and entry. */
nrf_status nrf_camera_path_read(const char *path, int def_w, int def_h, nrf_camera_path *out);
void nrf_camera_path_free(nrf_camera_path *p);

#endif
