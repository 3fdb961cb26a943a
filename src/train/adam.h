/* Adam (Kingma & Ba 2015) over one flat parameter array. */
#ifndef NRF_TRAIN_ADAM_H
#define NRF_TRAIN_ADAM_H

#include <stddef.h>
#include <stdint.h>

/* step is 1-based (bias correction). weight_decay is an L2 term added to the gradient. */
void nrf_adam_update(float *restrict p, float *restrict m, float *restrict v,
                     const float *restrict g, size_t n, double lr, double b1, double b2, double eps,
                     double weight_decay, int64_t step);

#endif
