/**
 * @file batch.c
 * @brief Batch runner for generated GPC C: init, reset and step M instances per call.
 *
 * Verifier-side, compiled by verify/batched.py into the cffi module beside
 * the generated C with
 *   -DGPC_PREFIX=<prefix> -DGPC_HEADER="<prefix>.h"
 * so one source serves every prefix and real type. It only loops over
 * arrays of instances and calls the generated public API, element i with
 * element i: the generated code and its interface are unchanged, and what
 * each instance computes is what one call of <prefix>_step computes.
 */
#include <stddef.h>

#include GPC_HEADER

#define GPC_CAT_(a, b) a##b
#define GPC_CAT(a, b) GPC_CAT_(a, b)
#define GPC_NAME(suffix) GPC_CAT(GPC_PREFIX, suffix)

void GPC_NAME(_init_many)(GPC_NAME(_instance_t) *inst, size_t m);
void GPC_NAME(_reset_many)(GPC_NAME(_instance_t) *inst, size_t m, GPC_NAME(_real_t) u0, GPC_NAME(_real_t) y0);
void GPC_NAME(_step_many)(GPC_NAME(_instance_t) *inst, const GPC_NAME(_in_t) *in, GPC_NAME(_out_t) *out,
                          size_t m);

/** @param[in,out] inst m instances, each initialised with <prefix>_init. @param[in] m count. */
void GPC_NAME(_init_many)(GPC_NAME(_instance_t) *inst, size_t m)
{
    size_t i;
    for (i = 0u; i < m; ++i) {
        GPC_NAME(_init)(&inst[i]);
    }
}

/** @param[in,out] inst m instances, each reset to (u0, y0). @param[in] m count. */
void GPC_NAME(_reset_many)(GPC_NAME(_instance_t) *inst, size_t m, GPC_NAME(_real_t) u0, GPC_NAME(_real_t) y0)
{
    size_t i;
    for (i = 0u; i < m; ++i) {
        GPC_NAME(_reset)(&inst[i], u0, y0);
    }
}

/** @param[in,out] inst m instances; @param[in] in their inputs; @param[out] out their outputs;
 *  @param[in] m count. Instance i is stepped on in[i] into out[i], in order i = 0 .. m-1. */
void GPC_NAME(_step_many)(GPC_NAME(_instance_t) *inst, const GPC_NAME(_in_t) *in, GPC_NAME(_out_t) *out,
                          size_t m)
{
    size_t i;
    for (i = 0u; i < m; ++i) {
        GPC_NAME(_step)(&inst[i], &in[i], &out[i]);
    }
}
