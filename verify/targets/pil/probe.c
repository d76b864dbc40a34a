/**
 * @file probe.c
 * @brief Stack high-water mark of the controller's step, for the processor-in-the-loop image.
 *
 * Linked with -Wl,--wrap=<prefix>_step, so the runner's call reaches
 * __wrap_<prefix>_step: it paints PIL_PROBE_BYTES of free stack below its own
 * stack pointer, calls the real step (__real_<prefix>_step), and finds the lowest
 * word overwritten. The largest depth over all steps (the step's whole stack,
 * its callees included, e.g. libgcc's soft-float routines) is printed at exit on
 * the semihosting console as "pil: step stack N" (or "pil: step stack >N" when the
 * whole probe region was used).
 *
 * Built by verify/pil/build.py with -DGPC_PREFIX=<prefix> -DGPC_HEADER="<prefix>.h".
 */
#include <stdint.h>

#include GPC_HEADER

#define GPC_CAT_(a, b) a##b
#define GPC_CAT(a, b) GPC_CAT_(a, b)
#define GPC_NAME(suffix) GPC_CAT(GPC_PREFIX, suffix)
#define PIL_WRAP GPC_CAT(__wrap_, GPC_NAME(_step))
#define PIL_REAL GPC_CAT(__real_, GPC_NAME(_step))

#ifndef PIL_PROBE_BYTES
#define PIL_PROBE_BYTES 2048u
#endif
#define PIL_PROBE_WORDS (PIL_PROBE_BYTES / 4u)
#define PIL_PAINT 0xC5A3E10Fu
#define SYS_WRITE0 0x04

typedef GPC_NAME(_instance_t) instance_t;
typedef GPC_NAME(_in_t) input_t;
typedef GPC_NAME(_out_t) output_t;

void PIL_WRAP(instance_t *inst, const input_t *in, output_t *out);
void PIL_REAL(instance_t *inst, const input_t *in, output_t *out);
void pil_at_exit(void);

static uint32_t pil_stack_max;
static int pil_stack_full;

/* The register variables are set right before the trap: a call in between would clobber r0/r1. */
static void pil_write0(const char *text)
{
    register int r0 __asm__("r0") = SYS_WRITE0;
    register const char *r1 __asm__("r1") = text;
    __asm__ volatile("bkpt 0xab" : "+r"(r0) : "r"(r1) : "memory");
}

__attribute__((noinline)) void PIL_WRAP(instance_t *inst, const input_t *in, output_t *out)
{
    volatile uint32_t *sp;
    volatile uint32_t *lo;
    volatile uint32_t *p;
    uint32_t used;

    __asm__ volatile("mov %0, sp" : "=r"(sp));
    lo = sp - PIL_PROBE_WORDS;
    for (p = lo; p < sp; ++p) {
        *p = PIL_PAINT;
    }
    PIL_REAL(inst, in, out);
    for (p = lo; (p < sp) && (*p == PIL_PAINT); ++p) {
    }
    used = (uint32_t)((uintptr_t)sp - (uintptr_t)p);
    if (used > pil_stack_max) {
        pil_stack_max = used;
    }
    if (p == lo) {
        pil_stack_full = 1;
    }
}

void pil_at_exit(void)
{
    static char msg[] = "pil: step stack >0000000000\n";
    char digits[10];
    uint32_t v = pil_stack_max;
    unsigned n = 0u;
    unsigned i;
    unsigned pos = 16u;

    if (pil_stack_full) {
        msg[pos++] = '>';
    }
    do {
        digits[n++] = (char)('0' + v % 10u);
        v /= 10u;
    } while (v != 0u);
    for (i = 0u; i < n; ++i) {
        msg[pos++] = digits[n - 1u - i];
    }
    msg[pos++] = '\n';
    msg[pos] = '\0';
    pil_write0(msg);
}
