#include "cli/opts.h"

#include "core/dist.h"
#include "core/fs.h"
#include "scene/dataset.h"

#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

int nrf_cli_error(const char *cmd) {
    /* a failure rank 0 has already reported for the whole job (core/dist.h) */
    if (!nrf_dist_quiet()) fprintf(stderr, "nerfc %s: %s\n", cmd, nrf_last_error());
    return 1;
}

/* "a|b|c" -> "a, b or c" */
static void choice_list(const char *choices, char *out, size_t cap) {
    size_t n = 0, k = strlen(choices);
    out[0] = 0;
    int bars = 0;
    for (size_t i = 0; i < k; i++) bars += choices[i] == '|';
    int seen = 0;
    for (size_t i = 0; i < k && n + 8 < cap; i++) {
        if (choices[i] == '|') {
            seen++;
            const char *sep = seen == bars ? " or " : ", ";
            n += (size_t)snprintf(out + n, cap - n, "%s", sep);
        } else {
            out[n++] = choices[i];
            out[n] = 0;
        }
    }
}

static int in_choices(const char *choices, const char *val) {
    size_t len = strlen(val);
    const char *p = choices;
    while (*p) {
        const char *e = strchr(p, '|');
        size_t n = e ? (size_t)(e - p) : strlen(p);
        if (n == len && len > 0 && !strncmp(p, val, n)) return 1;
        p += n + (e ? 1 : 0);
    }
    return 0;
}

static nrf_status parse_integer(const char *opt, const char *s, double lo, double hi,
                                long long *v) {
    char *end;
    errno = 0;
    long long x = strtoll(s, &end, 10);
    if (errno || end == s || *end || (double)x < lo || (double)x > hi)
        return nrf_fail(NRF_ERR_ARG, "%s: '%s' is not an integer in [%.0f, %.0f]", opt, s, lo, hi);
    *v = x;
    return NRF_OK;
}

static nrf_status parse_number(const char *opt, const char *s, double lo, double hi, double *v) {
    char *end;
    errno = 0;
    double x = strtod(s, &end);
    if (errno || end == s || *end || !isfinite(x) || x < lo || x > hi)
        return nrf_fail(NRF_ERR_ARG, "%s: '%s' is not a number in [%g, %g]", opt, s, lo, hi);
    *v = x;
    return NRF_OK;
}

/* --data DIR, or the dataset's own file as instant-ngp takes it (DIR/transforms.json,
 * DIR/transforms_train.json, DIR/poses_bounds.npy): the folder is what the loaders want. */
static nrf_status parse_data(const char *opt, const char *val, const char **out) {
    static char dir[4096];
    if (!*val) return nrf_fail(NRF_ERR_ARG, "%s: empty path", opt);
    *out = val;
    const char *slash = strrchr(val, '/');
    const char *base = slash ? slash + 1 : val;
    static const char *names[] = {"transforms.json", "transforms_train.json", "transforms_val.json",
                                  "transforms_test.json", "poses_bounds.npy"};
    int known = 0;
    for (size_t i = 0; i < sizeof names / sizeof *names; i++) known |= !strcmp(base, names[i]);
    if (!known || !nrf_file_exists(val)) return NRF_OK;
    if (!slash)
        snprintf(dir, sizeof dir, ".");
    else if ((size_t)(slash - val) < sizeof dir)
        snprintf(dir, sizeof dir, "%.*s", slash == val ? 1 : (int)(slash - val), val);
    else
        return nrf_fail(NRF_ERR_ARG, "%s: path too long", val);
    *out = dir;
    return NRF_OK;
}

static int takes_value(const nrf_opt *o) {
    return o->kind != NRF_OPT_FLAG && o->kind != NRF_OPT_UNFLAG && o->kind != NRF_OPT_RENAMED &&
           o->kind != NRF_OPT_SECTION;
}

static nrf_status parse_value(const nrf_opt *o, const char *val) {
    long long i = 0;
    double x = 0;
    switch (o->kind) {
    case NRF_OPT_INT:
        NRF_TRY(parse_integer(o->name, val, o->lo, o->hi, &i));
        if (o->multiple > 1 && i % o->multiple)
            return nrf_fail(NRF_ERR_ARG, "%s: %lld is not a multiple of %d", o->name, i,
                            o->multiple);
        *(int *)o->dst = (int)i;
        return NRF_OK;
    case NRF_OPT_I64:
        NRF_TRY(parse_integer(o->name, val, o->lo, o->hi, &i));
        *(int64_t *)o->dst = (int64_t)i;
        return NRF_OK;
    case NRF_OPT_DOUBLE:
        NRF_TRY(parse_number(o->name, val, o->lo, o->hi, &x));
        *(double *)o->dst = x;
        return NRF_OK;
    case NRF_OPT_FLOAT:
        NRF_TRY(parse_number(o->name, val, o->lo, o->hi, &x));
        *(float *)o->dst = (float)x;
        return NRF_OK;
    case NRF_OPT_STRING:
        *(const char **)o->dst = val;
        return NRF_OK;
    case NRF_OPT_PATH:
        if (!*val) return nrf_fail(NRF_ERR_ARG, "%s: empty path", o->name);
        *(const char **)o->dst = val;
        return NRF_OK;
    case NRF_OPT_DATA:
        return parse_data(o->name, val, (const char **)o->dst);
    case NRF_OPT_CHOICE:
        if (!in_choices(o->choices, val)) {
            char list[256];
            choice_list(o->choices, list, sizeof list);
            return nrf_fail(NRF_ERR_ARG, "%s: '%s' is not %s", o->name, val, list);
        }
        if (o->cap > 0)
            snprintf((char *)o->dst, o->cap, "%s", val);
        else
            *(const char **)o->dst = val;
        return NRF_OK;
    case NRF_OPT_CUSTOM:
        return o->parse(o->name, val, o->dst);
    default:
        return nrf_fail(NRF_ERR_STATE, "%s: not an option with a value", o->name);
    }
}

/* The option called name in c's tables, or NULL. */
static nrf_opt *find_opt(const nrf_cmd *c, const char *name) {
    for (int t = 0; t < 2; t++) {
        nrf_opt *tab = t ? c->extra : c->opts;
        int n = t ? c->n_extra : c->n;
        for (int k = 0; tab && k < n; k++)
            if (tab[k].kind != NRF_OPT_SECTION && !strcmp(tab[k].name, name)) return &tab[k];
    }
    return NULL;
}

int nrf_opts_parse(nrf_cmd *c, int argc, char **argv) {
    for (int k = 0; k < c->n; k++) c->opts[k].seen = 0;
    for (int k = 0; c->extra && k < c->n_extra; k++) c->extra[k].seen = 0;
    for (int i = 0; i < argc; i++) {
        const char *arg = argv[i];
        if (!strcmp(arg, "--help") || !strcmp(arg, "-h")) {
            nrf_opts_help(c, stdout);
            return 0;
        }
        nrf_opt *o = find_opt(c, arg);
        if (!o) {
            if (arg[0] != '-' && c->positional && !*c->positional) {
                *c->positional = arg;
                continue;
            }
            fprintf(stderr, "nerfc %s: unknown option '%s' (see nerfc %s --help)\n", c->cmd, arg,
                    c->cmd);
            return 2;
        }
        if (o->kind == NRF_OPT_RENAMED) {
            fprintf(stderr, "nerfc %s: %s: %s\n", c->cmd, o->name, o->help);
            return 2;
        }
        o->seen = 1;
        if (o->kind == NRF_OPT_FLAG || o->kind == NRF_OPT_UNFLAG) {
            *(int *)o->dst = o->kind == NRF_OPT_FLAG;
            continue;
        }
        if (i + 1 >= argc) {
            fprintf(stderr, "nerfc %s: %s needs a value (see nerfc %s --help)\n", c->cmd, o->name,
                    c->cmd);
            return 2;
        }
        if (parse_value(o, argv[++i]) != NRF_OK) return nrf_cli_error(c->cmd) + 1;
    }
    return -1;
}

int nrf_opts_seen(const nrf_cmd *c, const char *name) {
    const nrf_opt *o = find_opt(c, name);
    return o ? o->seen : 0;
}

static const char *default_meta(nrf_opt_kind k) {
    switch (k) {
    case NRF_OPT_INT:
    case NRF_OPT_I64:
        return "N";
    case NRF_OPT_DOUBLE:
    case NRF_OPT_FLOAT:
        return "X";
    case NRF_OPT_PATH:
        return "FILE";
    case NRF_OPT_DATA:
        return "DIR";
    default:
        return "V";
    }
}

#define HELP_COL 24

static void help_table(const nrf_opt *tab, int n, FILE *f) {
    for (int k = 0; k < n; k++) {
        const nrf_opt *o = &tab[k];
        if (!o->help || o->kind == NRF_OPT_RENAMED) continue;
        if (o->kind == NRF_OPT_SECTION) {
            fprintf(f, "%s\n", o->help);
            continue;
        }
        char left[128];
        int w = snprintf(left, sizeof left, "  %s%s%s", o->name, takes_value(o) ? " " : "",
                         takes_value(o) ? (o->meta ? o->meta : default_meta(o->kind)) : "");
        if (w + 1 > HELP_COL)
            fprintf(f, "%s\n%*s", left, HELP_COL, "");
        else
            fprintf(f, "%-*s", HELP_COL, left);
        for (const char *h = o->help; *h; h++) {
            fputc(*h, f);
            if (*h == '\n') fprintf(f, "%*s", HELP_COL, "");
        }
        fputc('\n', f);
    }
}

void nrf_opts_help(const nrf_cmd *c, FILE *f) {
    fputs(c->usage, f);
    help_table(c->opts, c->n, f);
    if (c->extra && c->n_extra > 0) {
        if (c->extra_heading) fprintf(f, "%s\n", c->extra_heading);
        help_table(c->extra, c->n_extra, f);
    }
    if (c->footer) fputs(c->footer, f);
}

nrf_status nrf_opt_background(const char *opt, const char *val, void *dst) {
    if (nrf_parse_background(val, (nrf_background *)dst) != NRF_OK)
        return nrf_fail(NRF_ERR_ARG, "%s: '%s' is not white, black or random", opt, val);
    return NRF_OK;
}

nrf_status nrf_opt_background_wb(const char *opt, const char *val, void *dst) {
    nrf_background bg;
    if (nrf_parse_background(val, &bg) != NRF_OK || bg == NRF_BG_RANDOM)
        return nrf_fail(NRF_ERR_ARG,
                        "%s: '%s' is not white or black (evaluation and rendering "
                        "use a fixed background)",
                        opt, val);
    *(nrf_background *)dst = bg;
    return NRF_OK;
}

const char *nrf_cli_field_choices(void) {
    static char list[256];
    if (!list[0])
        for (int i = 0; i < nrf_model_arch_count(); i++) {
            size_t n = strlen(list);
            snprintf(list + n, sizeof list - n, "%s%s", i ? "|" : "", nrf_model_arch_at(i)->name);
        }
    return list;
}

/* Appends "\n" and text (its own line breaks as spaces) to out[cap], wrapped at `width`. */
static size_t append_wrapped(char *out, size_t n, size_t cap, const char *text, size_t width) {
    size_t col = width; /* start with a line break */
    for (const char *p = text; *p && n + 2 < cap;) {
        while (*p == ' ' || *p == '\n') p++;
        size_t w = strcspn(p, " \n");
        if (!w) break;
        if (col + 1 + w > width) {
            out[n++] = '\n';
            col = 0;
        } else {
            out[n++] = ' ';
            col++;
        }
        for (size_t i = 0; i < w && n + 1 < cap; i++) out[n++] = p[i];
        col += w;
        p += w;
    }
    out[n] = 0;
    return n;
}

const char *nrf_cli_field_help(const char *dflt) {
    static char text[2048];
    size_t n = (size_t)snprintf(text, sizeof text, "field architecture (default %s):", dflt);
    for (int i = 0; i < nrf_model_arch_count() && n + 1 < sizeof text; i++) {
        const nrf_model_ops *a = nrf_model_arch_at(i);
        char line[512];
        snprintf(line, sizeof line, "%s: %s", a->name, a->summary ? a->summary : "");
        n = append_wrapped(text, n, sizeof text, line, 72);
    }
    return text;
}

/* --- scene options ----------------------------------------------------------------------- */

void nrf_scene_opts(nrf_opt out[NRF_SCENE_NOPTS], nrf_scene_args *sc) {
    nrf_opt t[NRF_SCENE_NOPTS] = {
        {.name = "--format",
         .kind = NRF_OPT_CHOICE,
         .dst = sc->format,
         .cap = sizeof sc->format,
         .meta = "F",
         .choices = "auto|blender|transforms|colmap|llff",
         .help = "blender|transforms|colmap|llff (default: detected)"},
        {.name = "--holdout-every",
         .kind = NRF_OPT_INT,
         .dst = &sc->holdout_every,
         .lo = 0,
         .hi = 1000000,
         .help = "without a split in the data, every Nth view is a test view (8)"},
        {.name = "--center",
         .kind = NRF_OPT_CHOICE,
         .dst = sc->center,
         .cap = sizeof sc->center,
         .meta = "C",
         .choices = "auto|focus|poses|points|none",
         .help = "focus|poses|points|none: scene centre (default: sparse points if\n"
                 "any, else the focus of the optical axes)"},
        {.name = "--scale",
         .kind = NRF_OPT_DOUBLE,
         .dst = &sc->scale,
         .lo = 1e-6,
         .hi = 1e6,
         .help = "scene scale (default: cameras 2.7 units from the centre)"},
        {.name = "--bounded",
         .kind = NRF_OPT_FLAG,
         .dst = &sc->bounded,
         .help = "no contraction outside [-1,1]^3 (real captures are unbounded)"},
        {.name = "--aabb-scale",
         .kind = NRF_OPT_DOUBLE,
         .dst = &sc->aabb_scale,
         .lo = 1e-3,
         .hi = 1e3,
         .help = "with --bounded: half-size of the box (default: the data's)"},
        {.name = "--ndc",
         .kind = NRF_OPT_FLAG,
         .dst = &sc->ndc,
         .help = "forward-facing (LLFF) captures: rays in NDC (default on for LLFF)"},
        {.name = "--no-ndc", .kind = NRF_OPT_UNFLAG, .dst = &sc->ndc, .help = "rays not in NDC"},
    };
    memcpy(out, t, sizeof t);
}

void nrf_scene_args_init(nrf_scene_args *sc) {
    memset(sc, 0, sizeof *sc);
    sc->scale = sc->aabb_scale = -1;
    sc->holdout_every = sc->bounded = sc->ndc = -1;
}

void nrf_scene_args_apply(const nrf_scene_args *sc, nrf_config *cfg) {
    if (sc->format[0]) snprintf(cfg->format, sizeof cfg->format, "%s", sc->format);
    if (sc->center[0]) snprintf(cfg->center, sizeof cfg->center, "%s", sc->center);
    if (sc->scale >= 0) cfg->scene_scale = sc->scale;
    if (sc->aabb_scale >= 0) cfg->aabb_scale = sc->aabb_scale;
    if (sc->holdout_every >= 0) cfg->holdout_every = sc->holdout_every;
    if (sc->bounded == 1) cfg->bounded = 1;
    if (sc->ndc >= 0) cfg->ndc_opt = sc->ndc;
}

static void add_part(char *msg, size_t cap, const char *fmt, ...) {
    size_t n = strlen(msg);
    if (n + 4 >= cap) return;
    if (n) n += (size_t)snprintf(msg + n, cap - n, "; ");
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg + n, cap - n, fmt, ap);
    va_end(ap);
}

static int same_number(double a, double b) {
    return fabs(a - b) <= 1e-9 * fmax(fabs(a), fabs(b));
}

int nrf_scene_args_contradictions(const nrf_scene_args *sc, const nrf_config *st, const char *whose,
                                  char *msg, size_t cap) {
    int n = 0;
    /* --format auto (detect) agrees with any stored format: the stored one is used */
    if (sc->format[0] && strcmp(sc->format, "auto") && strcmp(sc->format, st->format))
        n++, add_part(msg, cap, "--format %s contradicts the %s --format %s", sc->format, whose,
                      st->format);
    if (sc->center[0] && strcmp(sc->center, st->center))
        n++, add_part(msg, cap, "--center %s contradicts the %s --center %s", sc->center, whose,
                      st->center);
    if (sc->scale >= 0 && !same_number(sc->scale, st->scene_scale)) {
        n++;
        if (st->scene_scale > 0)
            add_part(msg, cap, "--scale %g contradicts the %s --scale %g", sc->scale, whose,
                     st->scene_scale);
        else
            add_part(msg, cap, "--scale %g contradicts the %s automatic scale", sc->scale, whose);
    }
    if (sc->aabb_scale >= 0 && !same_number(sc->aabb_scale, st->aabb_scale)) {
        n++;
        if (st->aabb_scale > 0)
            add_part(msg, cap, "--aabb-scale %g contradicts the %s --aabb-scale %g", sc->aabb_scale,
                     whose, st->aabb_scale);
        else
            add_part(msg, cap, "--aabb-scale %g contradicts the %s box (the data's aabb_scale)",
                     sc->aabb_scale, whose);
    }
    if (sc->holdout_every >= 0 && sc->holdout_every != st->holdout_every)
        n++, add_part(msg, cap, "--holdout-every %d contradicts the %s --holdout-every %d",
                      sc->holdout_every, whose, st->holdout_every);
    if (sc->bounded == 1 && st->contract)
        n++, add_part(msg, cap, "--bounded contradicts the %s unbounded (contracted) space", whose);
    if (sc->ndc >= 0 && sc->ndc != (st->ndc != 0))
        n++, add_part(msg, cap, "%s contradicts the %s %s", sc->ndc ? "--ndc" : "--no-ndc", whose,
                      st->ndc ? "--ndc (NDC rays)" : "--no-ndc (rays not in NDC)");
    return n;
}

void nrf_cli_load_opts(const nrf_config *cfg, nrf_load_opts *lo) {
    lo->format = cfg->format;
    lo->center = cfg->center;
    lo->scale = cfg->scene_scale;
    lo->aabb_scale = cfg->aabb_scale;
    lo->bounded = cfg->bounded;
    lo->holdout_every = cfg->holdout_every;
    lo->ndc = cfg->ndc_opt;
}
