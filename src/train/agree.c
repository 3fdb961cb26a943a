#include "train/agree.h"

#include "core/dist.h"

#include <cjson/cJSON.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* One item per key of the configuration, its JSON value shown. */
static nrf_status add_config(nrf_dist_items *l, const nrf_config *c) {
    char *json = nrf_config_to_json(c);
    cJSON *o = json ? cJSON_Parse(json) : NULL;
    free(json);
    if (!cJSON_IsObject(o)) {
        cJSON_Delete(o);
        return nrf_fail(NRF_ERR_NOMEM, "out of memory for the configuration");
    }
    for (cJSON *it = o->child; it; it = it->next) {
        if (!it->string || !strcmp(it->string, "threads")) continue; /* per process */
        char *v = cJSON_PrintUnformatted(it);
        if (!v) {
            cJSON_Delete(o);
            return nrf_fail(NRF_ERR_NOMEM, "out of memory for the configuration");
        }
        nrf_dist_items_add(l, v, strlen(v), v, "the configuration's \"%s\"", it->string);
        free(v);
    }
    cJSON_Delete(o);
    return NRF_OK;
}

static void add_dataset(nrf_dist_items *l, const nrf_dataset *ds) {
    char shown[64], buf[64];
    int64_t n = ds->n;
    snprintf(shown, sizeof shown, "%d", ds->n);
    nrf_dist_items_add(l, &n, sizeof n, shown, "the number of training views");
    for (int k = 0; k < ds->n; k++) {
        const nrf_camera *c = &ds->cams[k];
        const char *name = ds->names && ds->names[k] ? ds->names[k] : "";
        nrf_dist_items_add(l, name, strlen(name), name, "view %d's image name", k);
        const char *label = nrf_dataset_name(ds, k, buf, sizeof buf);
        int wh[2] = {c->w, c->h};
        snprintf(shown, sizeof shown, "%dx%d", c->w, c->h);
        nrf_dist_items_add(l, wh, sizeof wh, shown, "view %d (%.40s)'s size", k, label);
        float in[10] = {c->fx,   c->fy,   c->cx,   c->cy,   c->k[0],
                        c->k[1], c->k[2], c->k[3], c->p[0], c->p[1]};
        nrf_dist_items_add(l, in, sizeof in, NULL, "view %d (%.40s)'s intrinsics", k, label);
        int model = c->model;
        nrf_dist_items_add(l, &model, sizeof model, NULL, "view %d (%.40s)'s camera model", k,
                           label);
        snprintf(shown, sizeof shown, "centre %.5g %.5g %.5g", c->c2w[3], c->c2w[7], c->c2w[11]);
        nrf_dist_items_add(l, c->c2w, sizeof c->c2w, shown, "view %d (%.40s)'s pose", k, label);
    }
    float range[8] = {ds->near, ds->far};
    memcpy(range + 2, ds->aabb, sizeof ds->aabb);
    snprintf(shown, sizeof shown, "near %.5g, far %.5g", ds->near, ds->far);
    nrf_dist_items_add(l, range, sizeof range, shown, "the scene range (near, far, bounds)");
}

nrf_status nrf_train_agree(const nrf_model *m, const nrf_dataset *ds) {
    if (nrf_dist_size() == 1) return NRF_OK;
    nrf_dist_items l;
    nrf_dist_items_init(&l);
    nrf_status st = add_config(&l, &m->cfg);
    if (st == NRF_OK) {
        add_dataset(&l, ds);
        char shown[64];
        uint64_t np = m->n_params;
        snprintf(shown, sizeof shown, "%zu", m->n_params);
        nrf_dist_items_add(&l, &np, sizeof np, shown, "the parameter count");
        int64_t step = m->step;
        snprintf(shown, sizeof shown, "step %lld", (long long)m->step);
        nrf_dist_items_add(&l, &step, sizeof step, shown, "the model's step");
        nrf_dist_items_add(&l, m->params, sizeof(float) * m->n_params, NULL,
                           "the model's parameters");
        st = nrf_dist_agree(&l, "train");
    }
    nrf_dist_items_free(&l);
    return st;
}
