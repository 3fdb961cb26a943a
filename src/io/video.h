/* Video output through an external ffmpeg process: raw RGB frames are piped to its stdin, it
 * encodes H.264 (yuv420p; an odd side is padded by one black row or column) into a temporary
 * file beside the target, renamed into place when the encoder succeeds, so a failed or
 * interrupted encode leaves no partial video. */
#ifndef NRF_IO_VIDEO_H
#define NRF_IO_VIDEO_H

#include "core/status.h"

#include <stdint.h>
#include <stdio.h>
#include <sys/types.h>

typedef struct {
    pid_t pid; /* the encoder, 0 when none runs */
    int fd;    /* its stdin, -1 when closed */
    FILE *log; /* its stdout and stderr (an unlinked temporary) */
    int w, h;
    uint8_t *frame;
    char path[4096], tmp[4200];
} nrf_video;

/* Starts `encoder` (the full path of an ffmpeg executable, e.g. from nrf_find_program) encoding
 * w x h frames at fps to path (the folder is created; the container follows the extension, mp4
 * when there is none). */
nrf_status nrf_video_open(nrf_video *v, const char *encoder, const char *path, int w, int h,
                          double fps);
/* One frame, float RGB [h][w][3] in [0,1], top row first. A dead encoder is reported with the
 * last line it printed (and the video aborted). */
nrf_status nrf_video_frame(nrf_video *v, const float *rgb);
/* Ends the stream, waits for the encoder and renames the temporary into place. On failure the
 * message quotes the encoder's last line and nothing is left behind. */
nrf_status nrf_video_close(nrf_video *v);
/* Stops the encoder and removes the temporary; safe to call again, and after a failed
 * nrf_video_open or nrf_video_close. */
void nrf_video_abort(nrf_video *v);
/* For a fatal-signal handler (async-signal-safe): kills the running encoder and removes its
 * temporary file. */
void nrf_video_signal_cleanup(void);

#endif
