/* The option parser every subcommand shares: a table of {name, kind, destination, range,
 * help} per subcommand, one parse function (one message per kind of mistake), and the --help
 * text generated from the same table. */
#ifndef NRF_CLI_OPTS_H
#define NRF_CLI_OPTS_H

#include "core/status.h"
#include "model/model.h"

#include <stddef.h>
#include <stdio.h>

typedef enum {
    NRF_OPT_FLAG,    /* int *: set to 1 */
    NRF_OPT_UNFLAG,  /* int *: set to 0 */
    NRF_OPT_INT,     /* int *: an integer in [lo, hi] (a multiple of `multiple` when > 0) */
    NRF_OPT_I64,     /* int64_t *: an integer in [lo, hi] */
    NRF_OPT_DOUBLE,  /* double *: a finite number in [lo, hi] */
    NRF_OPT_FLOAT,   /* float *: a finite number in [lo, hi] */
    NRF_OPT_STRING,  /* const char **: any text */
    NRF_OPT_PATH,    /* const char **: a file or folder path (not empty) */
    NRF_OPT_DATA,    /* const char **: a dataset folder, or its transforms*.json or
                        poses_bounds.npy (then its folder) */
    NRF_OPT_CHOICE,  /* one of `choices` ("a|b|c"): into char[cap] when cap > 0, else into a
                        const char * */
    NRF_OPT_CUSTOM,  /* parse(opt, value, dst) */
    NRF_OPT_RENAMED, /* a spelling that is no longer accepted: refused with `help`, which names
                        the option to use instead */
    NRF_OPT_SECTION, /* not an option: `help` is a heading in --help */
} nrf_opt_kind;

typedef struct {
    const char *name; /* "--steps" */
    nrf_opt_kind kind;
    void *dst;
    double lo, hi;    /* INT, I64, DOUBLE, FLOAT */
    const char *meta; /* the value in --help ("N", "FILE"); NULL: the kind's default */
    const char *help; /* '\n' starts another line; NULL hides the option from --help */
    const char *choices;
    size_t cap;
    int multiple;
    nrf_status (*parse)(const char *opt, const char *val, void *dst);
    int seen; /* set by nrf_opts_parse */
} nrf_opt;

typedef struct {
    const char *cmd;    /* "train", "export mesh": the prefix of every message */
    const char *usage;  /* --help text before the options ("usage: nerfc train ...") */
    const char *footer; /* --help text after them, or NULL */
    nrf_opt *opts;
    int n;
    /* commands that take one bare argument (process IMAGES_DIR): where it goes, or NULL */
    const char **positional;
    /* a second table (the scene options), listed in --help under its heading */
    nrf_opt *extra;
    int n_extra;
    const char *extra_heading;
} nrf_cmd;

/* A command over the table `table` (an array). */
#define NRF_CMD(name_, usage_, table_)                                                             \
    {                                                                                              \
        .cmd = (name_), .usage = (usage_), .opts = (table_),                                       \
        .n = (int)(sizeof(table_) / sizeof *(table_))                                              \
    }

/* Parses argv[0..argc) against c's table. Returns -1 when the command should go on, otherwise
 * the exit code it should return: 0 after --help/-h (printed on stdout), 2 after a mistake (one
 * line on stderr: an unknown option, a missing or bad value, an old spelling). */
int nrf_opts_parse(nrf_cmd *c, int argc, char **argv);
/* The --help text: c->usage, one line (or more) per option, c->footer. */
void nrf_opts_help(const nrf_cmd *c, FILE *f);
/* Whether the option `name` was given. */
int nrf_opts_seen(const nrf_cmd *c, const char *name);
/* Prints "nerfc CMD: <the last error>" (nothing when rank 0 has already said it for the job:
 * nrf_dist_quiet) and returns 1. */
int nrf_cli_error(const char *cmd);

/* Train, eval and render read the same --split values, checked here. */
#define NRF_SPLITS "train|val|test|all"

/* The --field values: the registered architectures, "ngp|vanilla|nerfacto"
 * (model/registry.c); also the option's meta in --help. */
const char *nrf_cli_field_choices(void);
/* --field's help text: "field architecture (default DFLT):", then one line per registered
 * architecture, its name and summary. Static storage, rewritten by each call. */
const char *nrf_cli_field_help(const char *dflt);

/* --background: white|black|random (train), white|black (eval, render). */
nrf_status nrf_opt_background(const char *opt, const char *val, void *dst);
nrf_status nrf_opt_background_wb(const char *opt, const char *val, void *dst);

/* The scene options of train (how a capture is loaded and normalised), also accepted by eval
 * and render where they agree with the model's stored ones. Unset: format/center "", numbers
 * -1. */
typedef struct {
    char format[16], center[16];
    double scale, aabb_scale;
    int holdout_every, bounded, ndc;
} nrf_scene_args;

void nrf_scene_args_init(nrf_scene_args *sc);
/* Train: the given options into cfg. */
void nrf_scene_args_apply(const nrf_scene_args *sc, nrf_config *cfg);
/* Eval, render and train --resume: every given option must agree with the model's stored
 * configuration; a contradiction appends "GIVEN contradicts the WHOSE STORED" to msg (parts
 * separated by "; "). Returns the number of contradictions. */
int nrf_scene_args_contradictions(const nrf_scene_args *sc, const nrf_config *stored,
                                  const char *whose, char *msg, size_t cap);
/* Load options from a config's scene fields. */
void nrf_cli_load_opts(const nrf_config *cfg, nrf_load_opts *lo);

/* The table entries of the scene options, writing into sc. */
#define NRF_SCENE_NOPTS 8
void nrf_scene_opts(nrf_opt out[NRF_SCENE_NOPTS], nrf_scene_args *sc);

#endif
