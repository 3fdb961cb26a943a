/* Logging and the live progress line. Everything goes to stderr; stdout is kept for
 * machine-readable output (eval --json). */
#ifndef NRF_CORE_LOG_H
#define NRF_CORE_LOG_H

void nrf_log(const char *fmt, ...) __attribute__((format(printf, 1, 2)));
/* On a terminal: rewrites one status line in place. Otherwise: prints a plain line, at most
 * once every interval seconds unless force is set. */
void nrf_progress(int force, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
/* Ends the progress line (newline on a terminal). */
void nrf_progress_end(void);
void nrf_log_set_quiet(int quiet);
/* Silences log and progress whatever --quiet says (the ranks of a job other than 0). */
void nrf_log_mute(int muted);
double nrf_now(void); /* monotonic seconds */

#endif
