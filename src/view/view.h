/* The interactive viewer: an HTTP + WebSocket server (civetweb) that serves the page embedded
 * in the binary (view/assets/) and renders frames for each connected page from its own camera.
 * Progressive: while a camera moves, frames are rendered at a resolution chosen from the
 * measured rays/s for a target frame rate; when it stops, the frame is refined to full size
 * (max_res on the long side), and a new camera interrupts a refinement. Frames go out as JPEG
 * (PNG when a page asks for a lossless still).
 *
 * Two sources of pictures: a loaded model (`nerfc view`), rendered as it is, or a model that is
 * training (`nerfc train --viewer`): the training thread calls nrf_viewer_train_hook between
 * steps, which copies the parameters into one of two snapshot models (double buffer: the
 * renderer only reads a buffer no copy is writing, and a copy only writes a buffer no frame is
 * reading, so there are no torn reads and training never waits for a frame).
 *
 * A baked copy of the model (docs/baked.md; nrf_viewer_use_baked, nrf_viewer_bake) draws the
 * frames of a moving camera at full size: the page renders it with WebGL2 from GET /baked.nrf
 * (which needs the page's token), or, where the page cannot (no WebGL2, another mode than RGB),
 * the server's baked CPU renderer does; when the camera stops the model's own frame replaces it.
 *
 * Safety: binds to 127.0.0.1 by default. Every page served carries a per-process token that
 * its WebSocket must present, from the server's own Origin; the Host must name this server
 * (localhost, 127.0.0.1, [::1] or --host) with its port. A host that is not loopback also puts
 * the token in the printed URL (every request without it gets 403). Only the embedded assets are
 * served (anything else is 404), request headers and WebSocket messages are capped, a malformed
 * message closes only its connection, and at most NRF_VIEWER_MAX_CLIENTS pages connect at once. */
#ifndef NRF_VIEW_VIEW_H
#define NRF_VIEW_VIEW_H

#include "export/bake.h"
#include "model/model.h"
#include "scene/camera.h"
#include "train/train.h"

#include <stddef.h>

#define NRF_VIEWER_MAX_CLIENTS 8
#define NRF_VIEWER_MAX_SIDE 1920    /* largest frame side (max_res and stills) */
#define NRF_VIEWER_MAX_MESSAGE 8192 /* bytes in one message from a page */

typedef struct {
    const char *host;  /* "127.0.0.1" */
    int port;          /* 7007; 0: any free port */
    int max_res;       /* long side of refined frames, 512 */
    double target_fps; /* while moving, 15 */
    double share;      /* while training: the share of the cores rendering may take, 0.25 */
    int threads;       /* rendering threads when not training (0: all) */
} nrf_viewer_opts;

void nrf_viewer_opts_default(nrf_viewer_opts *o);

typedef struct nrf_viewer nrf_viewer;

/* Starts serving. model: the model the frames come from. With training = 0 it is rendered
 * directly (the viewer owns none of it, and nothing else may use it while the viewer runs);
 * with training = 1 it is the training model, read only by nrf_viewer_train_hook on the
 * training thread (two snapshot models of the same shape are made here). cams [n_cams]: the
 * training cameras in the model's frame, drawn as frustums (NULL: none). url gets the address to
 * open (with the token when one is needed). stop: set to ask training to stop (pause waits
 * for it), may be NULL. */
nrf_status nrf_viewer_start(nrf_viewer **out, const nrf_viewer_opts *o, nrf_model *model,
                            int training, const nrf_camera *cams, int n_cams, volatile int *stop,
                            char *url, size_t url_cap);
/* The nrf_train_hook of a training viewer (user: the viewer). */
double nrf_viewer_train_hook(void *user, const nrf_model *m, const nrf_train_progress *p);
/* Tells the pages that training ended (its last figures stay on show). */
void nrf_viewer_training_done(nrf_viewer *v);
/* The baked copy that frames of a moving camera come from (the file export baked writes:
 * DIR/baked.nrf). Loaded now; its scene frame must be the model's. When the viewed model is that
 * asset itself (nerfc view --baked DIR), it is not loaded twice. Call once, before any
 * nrf_viewer_bake. */
nrf_status nrf_viewer_use_baked(nrf_viewer *v, const char *path);
/* Bakes the model file at path (loaded again, so that frames go on meanwhile) with o on a thread
 * of its own and uses the result as nrf_viewer_use_baked does. views: the training views in the
 * model's frame, taken over (zeroed here, freed after the bake): o's culling cameras and fit
 * views are theirs; NULL or none: no culling and no fit. Returns at once; a model that does not
 * bake leaves the viewer as it was, with one log line saying why. A bake still running when the
 * viewer stops finishes on its own and is dropped (nrf_bake cannot be interrupted). */
void nrf_viewer_bake(nrf_viewer *v, const char *path, const nrf_bake_opts *o, nrf_dataset *views);
/* Stops serving, closes every connection and frees the viewer (NULL: nothing). */
void nrf_viewer_stop(nrf_viewer *v);

/* The embedded page assets (generated at build time from view/assets/). */
typedef struct {
    const char *path; /* "/index.html" */
    const char *mime;
    const unsigned char *data;
    size_t size;
} nrf_view_asset;
extern const nrf_view_asset nrf_view_assets[];
extern const int nrf_view_n_assets;

/* Frame encoding (view/encode.c). 8-bit RGB [w*h*3] -> a JPEG (quality 1..100) or a PNG in
 * memory (*out: malloc'ed, caller frees). */
nrf_status nrf_view_encode_jpeg(const unsigned char *rgb, int w, int h, int quality,
                                unsigned char **out, size_t *size);
nrf_status nrf_view_encode_png(const unsigned char *rgb, int w, int h, unsigned char **out,
                               size_t *size);
/* A rendered frame to 8-bit RGB: mode 0 colour (as nerfc render writes it), 1 the turbo map of
 * inverse depth between near and far (no surface: black, as render --depth's preview), 2
 * opacity as grey. */
void nrf_view_to_rgb8(int mode, int n, const float *rgb, const float *depth, const float *opacity,
                      float near, float far, unsigned char *out);

#endif
