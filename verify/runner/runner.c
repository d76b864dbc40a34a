/**
 * @file runner.c
 * @brief Stimulus/response runner for generated GPC C: reads input records,
 *        steps the controller and writes its outputs, for host and ARM builds.
 *
 * Built by verify/arm.py with
 *   -DGPC_PREFIX=<prefix> -DGPC_HEADER="<prefix>.h" -DGPC_REAL_SIZE=<4|8>
 * so the same source serves every prefix and every value type; GPC_REAL_SIZE
 * is checked against the generated <prefix>_real_t at compile time. A
 * fixed-point build (<prefix>_real_t an integer type: int32_t or int16_t
 * counts, R = 4 or 2) is recognised from that type itself, so no macro can
 * claim otherwise; its values are copied as they are, like the reals.
 *
 * Usage: runner [IN [OUT]]   ("-" or absent: standard input / output)
 *
 * All integers and reals are little-endian; reals are raw IEEE-754 bits of
 * R = GPC_REAL_SIZE bytes (fixed point: two's-complement counts of R bytes).
 * No padding anywhere.
 *
 * Stimulus:
 *   header  16 bytes: "GPCI", u16 version (1), u16 R, u32 flags (bit 0: write
 *           the instance state after every step; bit 2: the values are
 *           fixed-point counts, required by a fixed-point build and refused
 *           by a floating-point one), u32 reserved (0)
 *   records 4 + 2 R bytes each, until end of file:
 *           u8 kind (0 = step, 1 = reset), u8 new_measurement (0/1), u16 tau,
 *           real a, real b   (step: a = y, b = r; reset: a = u0, b = y0)
 *   The instance is initialised with <prefix>_init() before the first record.
 *
 * Response:
 *   header  24 bytes: "GPCO", u16 version (1), u16 R, u32 flags (as given),
 *           u32 N_Y, u32 N_DU, u32 WINDOW (lengths of the instance arrays)
 *   one record per step record, R + 12 bytes:
 *           real u, u32 delay, u32 row, u32 status
 *   and, with flag bit 0, directly after each of them the state:
 *           real yh[N_Y], real duh[N_DU], real u_prev, real r_prev,
 *           u32 tau_sum, u32 row, u32 status, u16 tau_ring[WINDOW],
 *           u16 tau_pos, u16 tau_count, u8 seen
 *   A buffered-method build (-DGPC_BUFFERED=1) sets bit 1 of the response
 *   flags, WINDOW is then N_BUF and the state reads
 *           real yh[N_Y], real duh[N_DU], real u_prev, real r_prev,
 *           real yb[N_BUF], u32 row, u32 status, u8 yb_have[N_BUF], u16 yb_pos, u8 seen
 *   A fixed-point build sets bit 2 of the response flags (reals are then counts).
 *
 * Exit status: 0 on success, 2 on a malformed stimulus, 3 on an I/O error.
 */
#include <limits.h>
#include <stdio.h>
#include <string.h>

#include GPC_HEADER

#if CHAR_BIT != 8
#error "runner: needs 8-bit bytes"
#endif
#if !defined(__BYTE_ORDER__) || (__BYTE_ORDER__ != __ORDER_LITTLE_ENDIAN__)
#error "runner: the record layout is little-endian and is copied as is; needs a little-endian target"
#endif

#define GPC_CAT_(a, b) a##b
#define GPC_CAT(a, b) GPC_CAT_(a, b)
#define GPC_NAME(suffix) GPC_CAT(GPC_PREFIX, suffix)

#ifndef GPC_BUFFERED
#define GPC_BUFFERED 0
#endif
#if GPC_BUFFERED
#define RUNNER_FLAG_BUFFERED 2u
#else
#define RUNNER_FLAG_BUFFERED 0u
#endif

typedef GPC_NAME(_real_t) real_t;
typedef GPC_NAME(_instance_t) instance_t;
typedef GPC_NAME(_in_t) input_t;
typedef GPC_NAME(_out_t) output_t;

/* A negative array size stops the build when the real type is not the one asked for. */
typedef char runner_real_size_matches[(sizeof(real_t) == (size_t)(GPC_REAL_SIZE)) ? 1 : -1];

/* 1 when real_t is an integer type (fixed point): 0.75 and 0.25 convert to the same integer, 0, and
 * stay apart as floats. An integer constant expression: nothing of it is left in the code. */
#define RUNNER_FIXED (((real_t)0.75) <= ((real_t)0.25))

#define RUNNER_VERSION 1u
#define RUNNER_FLAG_STATE 1u
#define RUNNER_FLAG_FIXED 4u
#define KIND_STEP 0u
#define KIND_RESET 1u
#define IN_HEADER_SIZE 16u
#define IN_RECORD_SIZE (4u + 2u * sizeof(real_t))
#define N_OF(array) (sizeof(array) / sizeof((array)[0]))

static int fail(int code, const char *what)
{
    (void)fprintf(stderr, "runner: %s\n", what);
    return code;
}

static uint16_t get_u16(const unsigned char *p)
{
    uint16_t v;
    memcpy(&v, p, sizeof v);
    return v;
}

static uint32_t get_u32(const unsigned char *p)
{
    uint32_t v;
    memcpy(&v, p, sizeof v);
    return v;
}

static real_t get_real(const unsigned char *p)
{
    real_t v;
    memcpy(&v, p, sizeof v);
    return v;
}

/* Appends n bytes at *pos of buf; the callers size buf for a whole record. */
static void put(unsigned char *buf, size_t *pos, const void *src, size_t n)
{
    memcpy(buf + *pos, src, n);
    *pos += n;
}

static void put_u16(unsigned char *buf, size_t *pos, uint16_t v)
{
    put(buf, pos, &v, sizeof v);
}

static void put_u32(unsigned char *buf, size_t *pos, uint32_t v)
{
    put(buf, pos, &v, sizeof v);
}

static void put_real(unsigned char *buf, size_t *pos, real_t v)
{
    put(buf, pos, &v, sizeof v);
}

static size_t put_state(unsigned char *buf, size_t pos, const instance_t *inst)
{
    size_t i;
    for (i = 0u; i < N_OF(inst->yh); ++i) {
        put_real(buf, &pos, inst->yh[i]);
    }
    for (i = 0u; i < N_OF(inst->duh); ++i) {
        put_real(buf, &pos, inst->duh[i]);
    }
    put_real(buf, &pos, inst->u_prev);
    put_real(buf, &pos, inst->r_prev);
#if GPC_BUFFERED
    for (i = 0u; i < N_OF(inst->yb); ++i) {
        put_real(buf, &pos, inst->yb[i]);
    }
    put_u32(buf, &pos, inst->row);
    put_u32(buf, &pos, inst->status);
    for (i = 0u; i < N_OF(inst->yb_have); ++i) {
        buf[pos] = inst->yb_have[i] ? 1u : 0u;
        pos += 1u;
    }
    put_u16(buf, &pos, inst->yb_pos);
#else
    put_u32(buf, &pos, inst->tau_sum);
    put_u32(buf, &pos, inst->row);
    put_u32(buf, &pos, inst->status);
    for (i = 0u; i < N_OF(inst->tau_ring); ++i) {
        put_u16(buf, &pos, inst->tau_ring[i]);
    }
    put_u16(buf, &pos, inst->tau_pos);
    put_u16(buf, &pos, inst->tau_count);
#endif
    buf[pos] = inst->seen ? 1u : 0u;
    return pos + 1u;
}

static int run(FILE *in, FILE *out)
{
    static instance_t inst;
    /* Each field is written at its size in the structs, without padding, so this bounds one
     * response record (and the 24-byte header). */
    static unsigned char obuf[sizeof(output_t) + sizeof(instance_t) + 32u];
    unsigned char head[IN_HEADER_SIZE];
    unsigned char rec[IN_RECORD_SIZE];
    uint32_t flags;
    const uint32_t fixed_flag = RUNNER_FIXED ? RUNNER_FLAG_FIXED : 0u;
    size_t got;
    size_t pos = 0u;

    if (fread(head, 1u, sizeof head, in) != sizeof head) {
        return fail(2, "stimulus shorter than its header");
    }
    if (memcmp(head, "GPCI", 4u) != 0) {
        return fail(2, "stimulus does not start with GPCI");
    }
    if (get_u16(head + 4) != RUNNER_VERSION) {
        return fail(2, "unsupported stimulus version");
    }
    if (get_u16(head + 6) != (uint16_t)sizeof(real_t)) {
        return fail(2, "stimulus real size differs from the build's real type");
    }
    flags = get_u32(head + 8);
    if ((flags & ~(RUNNER_FLAG_STATE | fixed_flag)) != 0u) {
        return fail(2, "unknown stimulus flags");
    }
    if ((flags & RUNNER_FLAG_FIXED) != fixed_flag) {
        return fail(2, "stimulus is not in fixed-point counts, the build is fixed point");
    }

    memcpy(obuf, "GPCO", 4u);
    pos = 4u;
    put_u16(obuf, &pos, (uint16_t)RUNNER_VERSION);
    put_u16(obuf, &pos, (uint16_t)sizeof(real_t));
    put_u32(obuf, &pos, flags | RUNNER_FLAG_BUFFERED);
    put_u32(obuf, &pos, (uint32_t)N_OF(inst.yh));
    put_u32(obuf, &pos, (uint32_t)N_OF(inst.duh));
#if GPC_BUFFERED
    put_u32(obuf, &pos, (uint32_t)N_OF(inst.yb));
#else
    put_u32(obuf, &pos, (uint32_t)N_OF(inst.tau_ring));
#endif
    if (fwrite(obuf, 1u, pos, out) != pos) {
        return fail(3, "cannot write the response");
    }

    GPC_NAME(_init)(&inst);
    while ((got = fread(rec, 1u, sizeof rec, in)) == sizeof rec) {
        unsigned kind = rec[0];
        if (rec[1] > 1u) {
            return fail(2, "new_measurement byte is neither 0 nor 1");
        }
        if (kind == KIND_RESET) {
            GPC_NAME(_reset)(&inst, get_real(rec + 4), get_real(rec + 4 + sizeof(real_t)));
        } else if (kind == KIND_STEP) {
            input_t x;
            output_t y;
            x.y = get_real(rec + 4);
            x.tau = get_u16(rec + 2);
            x.new_measurement = rec[1] != 0u;
            x.r = get_real(rec + 4 + sizeof(real_t));
            GPC_NAME(_step)(&inst, &x, &y);
            pos = 0u;
            put_real(obuf, &pos, y.u);
            put_u32(obuf, &pos, y.delay);
            put_u32(obuf, &pos, y.row);
            put_u32(obuf, &pos, y.status);
            if ((flags & RUNNER_FLAG_STATE) != 0u) {
                pos = put_state(obuf, pos, &inst);
            }
            if (fwrite(obuf, 1u, pos, out) != pos) {
                return fail(3, "cannot write the response");
            }
        } else {
            return fail(2, "unknown record kind");
        }
    }
    if (ferror(in)) {
        return fail(3, "cannot read the stimulus");
    }
    if (got != 0u) {
        return fail(2, "stimulus ends inside a record");
    }
    return 0;
}

int main(int argc, char **argv)
{
    FILE *in = stdin;
    FILE *out = stdout;
    int rc;

    if (argc > 3) {
        return fail(2, "usage: runner [IN [OUT]]");
    }
    if ((argc > 1) && (strcmp(argv[1], "-") != 0)) {
        in = fopen(argv[1], "rb");
        if (in == NULL) {
            return fail(3, "cannot open the stimulus file");
        }
    }
    if ((argc > 2) && (strcmp(argv[2], "-") != 0)) {
        out = fopen(argv[2], "wb");
        if (out == NULL) {
            return fail(3, "cannot open the response file");
        }
    }
    rc = run(in, out);
    if ((in != stdin) && (fclose(in) != 0) && (rc == 0)) {
        rc = fail(3, "cannot close the stimulus file");
    }
    if (out != stdout) {
        if ((fclose(out) != 0) && (rc == 0)) {
            rc = fail(3, "cannot close the response file");
        }
    } else if ((fflush(out) != 0) && (rc == 0)) {
        rc = fail(3, "cannot write the response");
    }
    return rc;
}
