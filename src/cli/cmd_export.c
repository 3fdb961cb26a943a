#include "cli/cli.h"

#include "core/fs.h"
#include "core/log.h"
#include "export/bake.h"
#include "export/gltf.h"
#include "export/mesh.h"
#include "export/mesh_tsdf.h"
#include "export/points.h"
#include "model/arch_baked.h"
#include "view/view.h"
#include "scene/load.h"
#include "train/cameras.h"

#include <errno.h>
#include <math.h>
#include <omp.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>

static const char *export_help =
    "usage: nerfc export mesh --model FILE --out mesh.glb|mesh.gltf|mesh.ply|mesh.obj [options]\n"
    "       nerfc export points --model FILE --out points.ply [options]\n"
    "       nerfc export cameras --model FILE --out cameras.json\n"
    "       nerfc export baked --model FILE --out DIR [options]\n"
    "\n"
    "mesh: the surface, simplified and textured from the field (glTF, PLY or OBJ).\n"
    "points: a point cloud of the surfaces seen from a set of views.\n"
    "cameras: the training poses (refined by train --optimize-cameras) as transforms.json.\n"
    "baked: a sparse 8-bit lattice for real-time rendering.\n"
    "nerfc export mesh --help, export points --help, export cameras --help and export baked\n"
    "--help list their options.\n";

static const char *baked_usage =
    "usage: nerfc export baked --model FILE --out DIR [options]\n"
    "\n"
    "Bakes a model into DIR/baked.nrf (docs/baked.md): the occupied blocks of a lattice over\n"
    "the scene box (contracted space for unbounded scenes), each point holding density,\n"
    "diffuse colour and features in 8 bits, and a tiny view MLP. The colours start from the\n"
    "field (its diffuse head where it has one, train --bakeable; else its colour along the\n"
    "directions the training views see each point from) and are then fitted, with the view\n"
    "MLP, to the training views' pixels (--fit).\n"
    "nerfc render --baked DIR and nerfc eval --baked DIR render it on the CPU;\n"
    "DIR/index.html renders it in a browser (WebGL2) when the folder is served over HTTP,\n"
    "e.g. python3 -m http.server -d DIR (docs/baked.md). A forward-facing model trained with\n"
    "NDC rays (LLFF's default) bakes a lattice over its NDC box.\n"
    "\n";

static const char *cameras_usage =
    "usage: nerfc export cameras --model FILE --out cameras.json\n"
    "\n"
    "Writes the model's training poses in transforms.json form (per frame: intrinsics at the\n"
    "training resolution, distortion, transform_matrix camera-to-world in the OpenGL\n"
    "convention, \"image\": the index in the training split), in the dataset's own\n"
    "coordinates (the scene frame undone). With train --optimize-cameras these are the\n"
    "refined poses (\"refined\": true), otherwise the poses the model was trained with.\n"
    "\n";

static const char *mesh_usage =
    "usage: nerfc export mesh --model FILE --out mesh.glb|mesh.gltf|mesh.ply|mesh.obj [options]\n"
    "\n"
    "Extracts the surface (marching cubes of the density on bounded scenes; on real captures the\n"
    "fused depth the model renders from its training cameras, inside the box of the capture's\n"
    "sparse points), drops small disconnected pieces, simplifies it to --faces triangles and\n"
    "textures it from the field: a UV atlas of --texture-size texels a side, each texel the\n"
    "field's view-independent colour. The format follows from the extension: .glb (binary glTF\n"
    "2.0, one file), .gltf (+ NAME.bin + NAME.png), .ply (binary, + NAME.png) or .obj (+ NAME.mtl "
    "+\n"
    "NAME.png); every format also carries normals, PLY and OBJ vertex colours. Coordinates are\n"
    "the dataset's own (they line up with its poses and sparse points; glTF turns them to its\n"
    "y-up axes, docs/mesh.md); --frame model gives the model's normalised frame.\n"
    "\n";

static const char *points_usage =
    "usage: nerfc export points --model FILE --out points.ply [options]\n"
    "\n"
    "Renders views, keeps pixels with opacity > 0.9 as points at their depth, with the\n"
    "rendered colour and the density-gradient normal; binary PLY. Points are in the dataset's\n"
    "own coordinates (--frame model: the model's normalised frame).\n"
    "\n";

static int has_ext(const char *path, const char *ext) {
    size_t n = strlen(path), e = strlen(ext);
    return n > e && !strcasecmp(path + n - e, ext);
}

static nrf_status parse_bbox(const char *opt, const char *s, void *dst) {
    float *bb = dst;
    const char *p = s;
    for (int k = 0; k < 6; k++) {
        char *end;
        errno = 0;
        double v = strtod(p, &end);
        if (errno || end == p || !isfinite(v) || (k < 5 ? *end != ',' : *end != 0))
            return nrf_fail(NRF_ERR_ARG, "%s: '%s' is not six numbers x0,y0,z0,x1,y1,z1", opt, s);
        bb[k] = (float)v;
        p = end + 1;
    }
    for (int k = 0; k < 3; k++)
        if (!(bb[k + 3] > bb[k]))
            return nrf_fail(NRF_ERR_ARG, "%s: '%s' needs x0 < x1, y0 < y1 and z0 < z1", opt, s);
    return NRF_OK;
}

/* Makes the output's folder and fails early (before minutes of sampling) when the output cannot
 * be created. */
static nrf_status probe_output(const char *path) {
    NRF_TRY(nrf_mkdirs_parent(path));
    nrf_atomic_file af;
    NRF_TRY(nrf_atomic_open(&af, path));
    nrf_atomic_abort(&af);
    return NRF_OK;
}

/* The box of a real capture's sparse points (the middle 96% of their sightings on each axis,
 * grown by 5%; model frame) from its training views ds. 0 when it has none. */
static int sparse_box(const nrf_dataset *ds, float box[6]) {
    float *pts = NULL;
    size_t n = 0;
    int ok = nrf_dataset_sparse_points(ds, &pts, &n) == NRF_OK && n > 0 &&
             nrf_points_box(pts, n, 0.02f, 0.05f, box) == NRF_OK;
    if (ok)
        nrf_log("mesh: the box of %zu sparse-point sightings: [%.3g %.3g %.3g, %.3g %.3g %.3g] "
                "(model frame)",
                n, box[0], box[1], box[2], box[3], box[4], box[5]);
    free(pts);
    return ok;
}

static int export_mesh(int argc, char **argv) {
    const char *cmd = "export mesh", *model = NULL, *out = NULL, *method = NULL, *data = NULL,
               *tex_from = NULL;
    nrf_mesh_opts mo;
    nrf_mesh_opts_default(&mo);
    int threads = 0, no_color = 0;
    const char *frame = NULL;
    nrf_opt opts[] = {
        {"--model", NRF_OPT_PATH, &model, .help = "model file (required)"},
        {"--out", NRF_OPT_PATH, &out, .help = "output .glb, .gltf, .ply or .obj (required)"},
        {"--faces", NRF_OPT_INT, &mo.faces, 0, 100000000,
         .help = "simplify to at most N triangles (default 300000; 0: keep every\n"
                 "triangle of marching cubes)"},
        {"--texture-size", NRF_OPT_INT, &mo.texture_size, 0, 16384,
         .help = "side of the square texture in texels (default 2048; 0: vertex\n"
                 "colours only, no texture)"},
        {"--keep-components", NRF_OPT_INT, &mo.keep_components, 0, 100000000,
         .help = "keep only the N largest connected pieces (default 0: no limit)"},
        {"--min-component", NRF_OPT_FLOAT, &mo.min_component, 0, 0.5, "F",
         .help = "drop pieces with fewer than F of all triangles (default 0.01;\n"
                 "the largest piece always stays; 0 keeps every piece)"},
        {"--method", NRF_OPT_CHOICE, &method, .meta = "M", .choices = "auto|density|tsdf",
         .help = "density (marching cubes at a density level), tsdf (fused depth maps\n"
                 "of the training cameras) or auto (default: tsdf on real captures)"},
        {"--resolution", NRF_OPT_INT, &mo.resolution, 2, 1024,
         .help = "grid samples along the box's longest side, 2..1024 (default 320;\n"
                 "tsdf: 256)"},
        {"--threshold", NRF_OPT_FLOAT, &mo.threshold, 1e-30, 1e30, "T",
         .help = "density iso-level (default: the level whose silhouettes best match\n"
                 "the model's own renders in 8 small orbit views)"},
        {"--bbox", NRF_OPT_CUSTOM, mo.bbox, .meta = "x0,y0,z0,x1,y1,z1", .parse = parse_bbox,
         .help = "region to mesh, in the --frame's coordinates (default: the\n"
                 "model's scene box; on real captures the box of the sparse points)"},
        {"--texture-from", NRF_OPT_CHOICE, &tex_from, .meta = "S", .choices = "auto|images|field",
         .help = "field (the colour the model renders along the training views that\n"
                 "see each point), images (those views' pixels) or auto (default: the\n"
                 "field; a model trained with --bakeable: its diffuse colour)"},
        {"--data", NRF_OPT_DATA, &data,
         .help = "the training data: images for the texture, sparse points for a real\n"
                 "capture's default box (default: the folder the model was trained on)"},
        {"--frame", NRF_OPT_CHOICE, &frame, .meta = "F", .choices = NRF_FRAMES,
         .help = "input (default: the dataset's coordinates) or model"},
        {"--no-color", NRF_OPT_FLAG, &no_color,
         .help = "no colours: no texture, no vertex colours"},
        {"--threads", NRF_OPT_INT, &threads, 1, 1024, .help = "OpenMP threads"},
    };
    nrf_cmd c = NRF_CMD(cmd, mesh_usage, opts);
    int prc = nrf_opts_parse(&c, argc, argv);
    if (prc >= 0) return prc;
    if (nrf_opts_seen(&c, "--bbox")) mo.use_bbox = 1;
    if (no_color) mo.colors = 0, mo.texture_size = 0;
    if (threads > 0) omp_set_num_threads(threads);
    if (!model || !out) {
        fprintf(stderr, "nerfc export mesh: needs --model FILE and --out "
                        "FILE.glb|FILE.gltf|FILE.ply|FILE.obj\n");
        return 2;
    }
    nrf_mesh_format fmt = nrf_mesh_format_of(out);
    if (fmt == NRF_MESH_FMT_NONE) {
        fprintf(stderr,
                "nerfc export mesh: --out '%s': unknown mesh format (use .glb, .gltf, .ply or "
                ".obj)\n",
                out);
        return 2;
    }
    if (mo.texture_size > 0 && mo.texture_size < 16) {
        fprintf(stderr, "nerfc export mesh: --texture-size %d: use 0 (no texture) or 16..16384\n",
                mo.texture_size);
        return 2;
    }
    if (method)
        mo.method = !strcmp(method, "density") ? NRF_MESH_DENSITY
                    : !strcmp(method, "tsdf")  ? NRF_MESH_TSDF
                                               : NRF_MESH_AUTO;
    if (probe_output(out) != NRF_OK) return nrf_cli_error(cmd);
    nrf_model m;
    if (nrf_model_load(&m, model, 256, 0) != NRF_OK) return nrf_cli_error(cmd);
    int model_frame = frame && !strcmp(frame, "model");
    if (mo.use_bbox && !model_frame) nrf_cli_box_to_model(&m, mo.bbox);
    int tsdf = mo.method == NRF_MESH_TSDF || (mo.method == NRF_MESH_AUTO && m.cfg.contract);
    int want_box = !mo.use_bbox && tsdf;
    /* auto is the field: it scored above the images on lego (docs/mesh.md) */
    int want_images = mo.colors && tex_from && !strcmp(tex_from, "images");
    /* the training views: their pixels and their sparse points */
    nrf_dataset ds = {0};
    int have_ds = 0;
    const char *dir = data ? data : m.data_dir[0] ? m.data_dir : NULL;
    if ((want_box || want_images) && !m.cfg.ndc) {
        nrf_load_opts lo;
        /* full resolution for the pixels; the model's for the sparse points alone */
        nrf_cli_model_load_opts(&m, model, "train", want_images ? 1 : 0, &lo);
        if (dir && nrf_dataset_load(&ds, dir, &lo) == NRF_OK) {
            have_ds = 1;
        } else if (tex_from && !strcmp(tex_from, "images")) {
            if (!dir)
                nrf_fail(NRF_ERR_ARG, "%s: no training folder recorded: give --data DIR", model);
            nrf_model_free(&m);
            return nrf_cli_error(cmd);
        } else {
            nrf_log("warning: %s: %s; the texture comes from the field%s", dir ? dir : model,
                    dir ? nrf_last_error() : "no training folder recorded (give --data DIR)",
                    want_box ? " and the mesh covers the model's box (or give --bbox)" : "");
        }
    }
    if (want_box && have_ds) {
        if (sparse_box(&ds, mo.bbox))
            mo.use_bbox = 1;
        else
            nrf_log("warning: %s has no sparse points: the mesh covers the model's box (or give "
                    "--bbox)",
                    dir);
    }
    if (want_images && have_ds) mo.images = &ds;
    double t0 = nrf_now();
    nrf_mesh mesh;
    nrf_mesh_info info;
    nrf_status es = nrf_export_mesh(&m, &mo, &mesh, &info);
    nrf_dataset_free(&ds);
    if (es != NRF_OK) {
        nrf_model_free(&m);
        nrf_fail_prefix(NRF_ERR_STATE, "%s", model);
        return nrf_cli_error(cmd);
    }
    /* glTF: the up direction of the coordinates written (the model frame's +z) */
    float up[3] = {0, 0, 1};
    if (!model_frame) {
        nrf_cli_mesh_to_input(&m, &mesh);
        up[0] = m.frame[8], up[1] = m.frame[9], up[2] = m.frame[10];
    }
    nrf_model_free(&m);
    int rc = 0;
    nrf_status ws = fmt == NRF_MESH_FMT_GLB    ? nrf_mesh_write_gltf(&mesh, out, 1, up)
                    : fmt == NRF_MESH_FMT_GLTF ? nrf_mesh_write_gltf(&mesh, out, 0, up)
                                               : nrf_mesh_write(&mesh, out);
    if (ws != NRF_OK) {
        rc = nrf_cli_error(cmd);
    } else {
        char how[160] = "";
        if (info.method == NRF_MESH_TSDF)
            snprintf(how, sizeof how, "fused depth of the training views");
        else if (info.calibrated)
            snprintf(how, sizeof how,
                     "density threshold %.3g fitted to the model's silhouettes, "
                     "IoU %.3f",
                     info.threshold, info.calib_iou);
        else
            snprintf(how, sizeof how, "density threshold %.3g", info.threshold);
        nrf_log("mesh: %d triangles from marching cubes (%d^3 grid, %s); %d of %d pieces kept "
                "(%d triangles dropped)%s",
                info.mc_tris, info.resolution, how, info.components_kept, info.components,
                info.tris_dropped, info.simplified_tris ? "; simplified" : "");
        if (mesh.tex)
            nrf_log("mesh: %dx%d texture, %d charts covering %.0f%% of it (%.0f texels per unit), "
                    "colours %s (%.1f%% of texels seen by no view)",
                    mesh.tex_w, mesh.tex_h, info.charts, 100.0 * info.atlas_fill,
                    info.texels_per_unit,
                    info.tex_diffuse  ? "of the view-independent head"
                    : info.tex_images ? "averaged over the training images that see each point"
                                      : "the field's, averaged over the views that see each point",
                    100.0 * info.tex_unseen);
        nrf_log("wrote %s: %d vertices, %d triangles in %.1fs", out, mesh.n_verts, mesh.n_tris,
                nrf_now() - t0);
    }
    nrf_mesh_free(&mesh);
    return rc;
}

static int export_points(int argc, char **argv) {
    const char *cmd = "export points", *model = NULL, *out = NULL, *data = NULL, *frame = NULL;
    int views = 0, downscale = 0;
    nrf_points_opts po;
    nrf_points_opts_default(&po);
    int threads = 0;
    nrf_opt opts[] = {
        {"--model", NRF_OPT_PATH, &model, .help = "model file (required)"},
        {"--out", NRF_OPT_PATH, &out, .help = "output .ply (required)"},
        {"--limit", NRF_OPT_INT, &po.max_points, 1, 100000000,
         .help = "at most N points, a uniform random subset (default 1000000)"},
        {"--data", NRF_OPT_DATA, &data,
         .help = "render the training cameras of this dataset, any format, loaded\n"
                 "with the model's scene options and frame (default: orbit views)"},
        {"--downscale", NRF_OPT_INT, &downscale, 1, 64,
         .help = "with --data: cameras at 1/N resolution (default: the model's)"},
        {"--frame", NRF_OPT_CHOICE, &frame, .meta = "F", .choices = NRF_FRAMES,
         .help = "input (default: the dataset's coordinates) or model"},
        {"--views", NRF_OPT_INT, &views, 1, 100000,
         .help = "use N views (evenly spaced training cameras; orbit default 60)"},
        {"--threads", NRF_OPT_INT, &threads, 1, 1024, .help = "OpenMP threads"},
        {"--n", NRF_OPT_RENAMED,
         .help = "the point count is now --limit N (as in eval and render)"},
    };
    nrf_cmd c = NRF_CMD(cmd, points_usage, opts);
    int prc = nrf_opts_parse(&c, argc, argv);
    if (prc >= 0) return prc;
    if (threads > 0) omp_set_num_threads(threads);
    if (!model || !out) {
        fprintf(stderr, "nerfc export points: needs --model FILE and --out FILE.ply\n");
        return 2;
    }
    if (!has_ext(out, ".ply")) {
        fprintf(stderr, "nerfc export points: --out '%s': points are written as .ply\n", out);
        return 2;
    }
    if (downscale && !data) {
        fprintf(stderr, "nerfc export points: --downscale goes with --data DIR\n");
        return 2;
    }
    if (probe_output(out) != NRF_OK) return nrf_cli_error(cmd);
    nrf_model m;
    if (nrf_model_load(&m, model, 1024, 0) != NRF_OK) return nrf_cli_error(cmd);
    nrf_dataset ds = {0};
    nrf_camera *cams = NULL;
    int n_cams = 0;
    if (data) {
        /* any format, loaded as training loaded it: the stored scene options and frame */
        nrf_load_opts lo;
        nrf_cli_model_load_opts(&m, model, "train", downscale, &lo);
        if (nrf_dataset_load(&ds, data, &lo) != NRF_OK) {
            nrf_model_free(&m);
            return nrf_cli_error(cmd);
        }
        n_cams = views > 0 && views < ds.n ? (int)views : ds.n;
        cams = malloc(sizeof(nrf_camera) * (size_t)n_cams);
        if (!cams) {
            nrf_dataset_free(&ds);
            nrf_model_free(&m);
            fprintf(stderr, "nerfc export points: out of memory\n");
            return 1;
        }
        for (int k = 0; k < n_cams; k++) cams[k] = ds.cams[(int)((long)k * ds.n / n_cams)];
        nrf_dataset_free(&ds);
    } else if (views > 0) {
        po.orbit_views = (int)views;
    }
    double t0 = nrf_now();
    nrf_mesh pts;
    nrf_status s = nrf_export_points(&m, cams, n_cams, &po, &pts);
    free(cams);
    if (s == NRF_OK && !(frame && !strcmp(frame, "model"))) nrf_cli_mesh_to_input(&m, &pts);
    nrf_model_free(&m);
    if (s != NRF_OK) {
        nrf_fail_prefix(s, "%s", model);
        return nrf_cli_error(cmd);
    }
    int rc = 0;
    if (nrf_mesh_write_ply(&pts, out) != NRF_OK)
        rc = nrf_cli_error(cmd);
    else
        nrf_log("wrote %s: %d points in %.1fs", out, pts.n_verts, nrf_now() - t0);
    nrf_mesh_free(&pts);
    return rc;
}

static int export_cameras(int argc, char **argv) {
    const char *cmd = "export cameras", *model = NULL, *out = NULL;
    nrf_opt opts[] = {
        {"--model", NRF_OPT_PATH, &model, .help = "model file (required)"},
        {"--out", NRF_OPT_PATH, &out, .help = "output .json (required)"},
    };
    nrf_cmd c = NRF_CMD(cmd, cameras_usage, opts);
    int prc = nrf_opts_parse(&c, argc, argv);
    if (prc >= 0) return prc;
    if (!model || !out) {
        fprintf(stderr, "nerfc export cameras: needs --model FILE and --out FILE.json\n");
        return 2;
    }
    if (probe_output(out) != NRF_OK) return nrf_cli_error(cmd);
    nrf_model m;
    if (nrf_model_load(&m, model, 256, 0) != NRF_OK) return nrf_cli_error(cmd);
    nrf_status s = nrf_cameras_export(&m, out);
    int n = m.n_images, refined = m.cam_off < m.n_params;
    nrf_model_free(&m);
    if (s != NRF_OK) {
        nrf_fail_prefix(s, "%s", model);
        return nrf_cli_error(cmd);
    }
    nrf_log("wrote %s: %d %s training poses", out, n, refined ? "refined" : "recorded");
    return 0;
}

/* The page that renders DIR/baked.nrf in a browser (view/assets/baked.html), self-contained:
 * its <script src="baked_gl.js"> (the renderer the viewer serves at /baked_gl.js) inlined. */
static nrf_status write_page(const char *dir) {
    static const char tag[] = "<script src=\"baked_gl.js\"></script>";
    const nrf_view_asset *page = NULL, *gl = NULL;
    for (int i = 0; i < nrf_view_n_assets; i++) {
        if (!strcmp(nrf_view_assets[i].path, "/baked.html")) page = &nrf_view_assets[i];
        if (!strcmp(nrf_view_assets[i].path, "/baked_gl.js")) gl = &nrf_view_assets[i];
    }
    if (!page || !gl) return nrf_fail(NRF_ERR_STATE, "the baked page is not built in");
    /* the assets are NUL-terminated byte arrays (scripts/embed_assets.cmake) */
    const char *html = (const char *)page->data, *js = (const char *)gl->data;
    const char *at = strstr(html, tag);
    if (!at || strlen(html) != page->size || strlen(js) != gl->size || strstr(js, "</script"))
        return nrf_fail(NRF_ERR_STATE, "the built-in baked page cannot inline baked_gl.js");
    size_t pre = (size_t)(at - html), post = page->size - pre - (sizeof tag - 1);
    size_t n = pre + 8 + gl->size + 9 + post;
    char *buf = malloc(n), path[4096];
    if (!buf) return nrf_fail(NRF_ERR_NOMEM, "out of memory");
    memcpy(buf, html, pre);
    memcpy(buf + pre, "<script>", 8);
    memcpy(buf + pre + 8, js, gl->size);
    memcpy(buf + pre + 8 + gl->size, "</script>", 9);
    memcpy(buf + pre + 17 + gl->size, at + sizeof tag - 1, post);
    nrf_status s = nrf_path_join(path, sizeof path, dir, "index.html");
    if (s == NRF_OK) s = nrf_write_file_atomic(path, buf, n);
    free(buf);
    return s;
}

static int export_baked(int argc, char **argv) {
    const char *cmd = "export baked", *model = NULL, *out = NULL, *data = NULL;
    nrf_bake_opts bo;
    nrf_bake_opts_default(&bo);
    int threads = 0;
    nrf_opt opts[] = {
        {"--model", NRF_OPT_PATH, &model, .help = "model file (required)"},
        {"--out", NRF_OPT_PATH, &out, .meta = "DIR",
         .help = "output folder, made if missing: DIR/baked.nrf and DIR/index.html\n(required)"},
        {"--res", NRF_OPT_INT, &bo.res, 8, NRF_BAKED_MAX_RES, .multiple = 8,
         .help = "lattice cells per side, a multiple of 8 (default 640 for bounded\n"
                 "scenes, 400 for unbounded ones)"},
        {"--step", NRF_OPT_FLOAT, &bo.step, 0.05, 8, "CELLS",
         .help = "ray-march step of the renderers in cells (default 1.25)"},
        {"--min-alpha", NRF_OPT_FLOAT, &bo.min_alpha, 1e-5, 0.5, "A",
         .help = "density giving less opacity than A over one step (or less than\n"
                 "the model's occupancy threshold, where lower) is stored as empty\n"
                 "space (default 0.01; lower keeps faint matter, costs blocks)"},
        {"--data", NRF_OPT_PATH, &data,
         .help = "the training views for --cull (default: the folder the model was\n"
                 "trained on)"},
        {"--cull", NRF_OPT_FLOAT, &bo.cull, 0, 1, "W",
         .help = "drop the blocks that give no training pixel's ray W or more of its\n"
                 "colour, nor one of the fit's teacher views (default 0.1; 0: keep\n"
                 "every block, no data needed)"},
        {"--fit", NRF_OPT_DOUBLE, &bo.fit_seconds, 0, 86400, "SEC",
         .help = "fit the baked colours, features and view MLP to the training\n"
                 "views for SEC seconds (default 180; 0: keep the field's values)"},
        {"--fit-teacher", NRF_OPT_FLOAT, &bo.fit_teacher, 0, 1, "F",
         .help = "share of the fit's rays drawn from the model's own renders of views\n"
                 "between the training cameras (default 0.5 for unbounded scenes, 0\n"
                 "for bounded ones; 0: training pixels only)"},
        {"--fit-smooth", NRF_OPT_FLOAT, &bo.fit_smooth, 0, 1, "W",
         .help = "weight of the fit's smoothness prior: each point a ray touches is\n"
                 "also pulled towards its lattice neighbours (default 0.001 for\n"
                 "unbounded scenes, 0 for bounded ones)"},
        {"--fit-density", NRF_OPT_INT, &bo.fit_density, 0, 1, "0|1",
         .help = "1: the fit also fits the density of the points that hold some,\n"
                 "sharpening what the lattice's interpolation blurs (default 1;\n"
                 "0: the density stays as baked)"},
        {"--threads", NRF_OPT_INT, &threads, 1, 1024, .help = "OpenMP threads"},
    };
    nrf_cmd c = NRF_CMD(cmd, baked_usage, opts);
    int prc = nrf_opts_parse(&c, argc, argv);
    if (prc >= 0) return prc;
    if (threads > 0) omp_set_num_threads(threads);
    if (!model || !out) {
        fprintf(stderr, "nerfc export baked: needs --model FILE and --out DIR\n");
        return 2;
    }
    char asset[4096];
    if (nrf_mkdirs(out) != NRF_OK ||
        nrf_path_join(asset, sizeof asset, out, "baked.nrf") != NRF_OK ||
        probe_output(asset) != NRF_OK)
        return nrf_cli_error(cmd);
    nrf_model m;
    if (nrf_model_load(&m, model, 256, 0) != NRF_OK) return nrf_cli_error(cmd);
    /* the training views for visibility culling, in the model's frame as eval loads them */
    nrf_dataset ds = {0};
    if (bo.cull > 0 || bo.fit_seconds > 0) {
        if (!data) data = m.data_dir[0] ? m.data_dir : NULL;
        nrf_load_opts lo;
        nrf_cli_model_load_opts(&m, model, "train", 0, &lo);
        if (!data || nrf_cli_load_dataset(&ds, data, &lo) != NRF_OK) {
            if (!data)
                nrf_fail(NRF_ERR_ARG,
                         "%s: no training folder recorded: give --data DIR (the "
                         "training views for --cull and --fit) or --cull 0 --fit 0",
                         model);
            nrf_model_free(&m);
            return nrf_cli_error(cmd);
        }
        bo.cams = ds.cams, bo.ncams = ds.n, bo.fit_ds = &ds;
    }
    double t0 = nrf_now();
    nrf_baked b;
    nrf_status bs = nrf_bake(&m, &bo, &b);
    nrf_dataset_free(&ds);
    if (bs != NRF_OK) {
        nrf_model_free(&m);
        nrf_fail_prefix(NRF_ERR_ARG, "%s", model);
        return nrf_cli_error(cmd);
    }
    /* the baked model keeps the scene (frame, views, range, box) and the loading options */
    nrf_model bm;
    nrf_status s = nrf_baked_model_from(&bm, &m, &b);
    if (s == NRF_OK) {
        s = nrf_model_save(&bm, asset);
        if (s == NRF_OK) s = write_page(out);
        nrf_model_free(&bm);
    }
    nrf_model_free(&m);
    if (s != NRF_OK) return nrf_cli_error(cmd);
    FILE *fp = fopen(asset, "rb");
    long size = -1;
    if (fp && fseek(fp, 0, SEEK_END) == 0) size = ftell(fp);
    if (fp) fclose(fp);
    nrf_log("wrote %s (%.1f MB) and %s/index.html in %.1fs", asset, (double)size / 1e6, out,
            nrf_now() - t0);
    return 0;
}

int nrf_cmd_export(int argc, char **argv) {
    if (argc >= 1 && !strcmp(argv[0], "baked")) return export_baked(argc - 1, argv + 1);
    if (argc >= 1 && !strcmp(argv[0], "mesh")) return export_mesh(argc - 1, argv + 1);
    if (argc >= 1 && !strcmp(argv[0], "points")) return export_points(argc - 1, argv + 1);
    if (argc >= 1 && !strcmp(argv[0], "cameras")) return export_cameras(argc - 1, argv + 1);
    if (argc >= 1 && (!strcmp(argv[0], "--help") || !strcmp(argv[0], "-h"))) {
        fputs(export_help, stdout);
        return 0;
    }
    if (argc == 0)
        fprintf(stderr,
                "nerfc export: needs 'mesh', 'points', 'cameras' or 'baked' (see nerfc export "
                "--help)\n");
    else
        fprintf(stderr,
                "nerfc export: unknown export '%s': use mesh, points, cameras or baked (see "
                "nerfc export --help)\n",
                argv[0]);
    return 2;
}
