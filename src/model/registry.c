/* The architectures nerfc knows: a new one is a file of its own and a line here. */
#include "model/model.h"

#include <string.h>

extern const nrf_model_ops nrf_arch_ngp, nrf_arch_vanilla, nrf_arch_nerfacto, nrf_arch_baked;

static const nrf_model_ops *const archs[] = {
    &nrf_arch_ngp,
    &nrf_arch_vanilla,
    &nrf_arch_nerfacto,
};

/* Architectures that export makes and commands load, but train does not (not listed by
 * nrf_model_arch_at): the baked lattice. */
static const nrf_model_ops *const load_only[] = {
    &nrf_arch_baked,
};

int nrf_model_arch_count(void) {
    return (int)(sizeof archs / sizeof *archs);
}

const nrf_model_ops *nrf_model_arch_at(int i) {
    return i >= 0 && i < nrf_model_arch_count() ? archs[i] : NULL;
}

const nrf_model_ops *nrf_model_arch(const char *name) {
    for (int i = 0; name && i < nrf_model_arch_count(); i++)
        if (!strcmp(archs[i]->name, name)) return archs[i];
    for (size_t i = 0; name && i < sizeof load_only / sizeof *load_only; i++)
        if (!strcmp(load_only[i]->name, name)) return load_only[i];
    return NULL;
}
