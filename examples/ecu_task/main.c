/**
 * @file main.c
 * @brief Host demo of the 1 ms task: the paper's ARX clutch model (11) in closed loop through
 *        a lossy, delaying CAN network, every frame packed and unpacked by the generated CAN C.
 *
 * Each tick k: the plant gives y(k) from the voltage the valve driver applied; the sensor
 * encodes y(k) and k into a CLUTCH_SENSOR frame; each hop (sensor -> ECU, ECU -> valve driver)
 * loses a frame with probability 1/10 or delays it 0..6 ticks (a 32-bit LCG decides, sensor
 * frame first); the ECU task takes the frames arriving at k and sends a CLUTCH_VALVE_CMD frame;
 * the valve driver takes the command frames arriving at k, keeps the newest by sample index and
 * applies its voltage (0 V before the first). The setpoint is 10 mm, 15 mm from tick 1000,
 * 10 mm from tick 2000. examples/ecu_task/twin.py does all of this in Python, bit for bit.
 *
 * `ecu_task --trace` also prints one line per tick:
 *   T k <y bits> <u bits> <applied voltage bits> <status> <delay>
 * (y: the plant's double; u: the controller's real; applied: the float the valve driver decoded).
 *
 * `ecu_task --log FILE` writes the controller's log, one row per tick, in the CSV format
 * `codegen verify --log FILE` checks back to back against the design:
 *   k,y,r,tau,new_measurement,u,status
 * (the step's inputs task.in and outputs task.last; reals as C99 hex floats, %a, so exact).
 *
 * Exit status 0 when the output settles at the final setpoint and the voltage stayed
 * within [0, 12] V, 1 otherwise.
 */
#include <stdio.h>
#include <string.h>

#include "dq250_can.h"
#include "ecu_task.h"

#define TICKS 3000u
#define SEGMENT 1000u                 /* ticks per setpoint */
#define MAX_DELAY 6u                  /* each hop delays a frame by 0..MAX_DELAY ticks */
#define LOSS_ONE_IN 10u               /* each hop loses one frame in LOSS_ONE_IN */
#define SLOTS 8u                      /* > MAX_DELAY: frames arriving at tick t sit in slot t % SLOTS */
#define PER_SLOT (MAX_DELAY + 1u)     /* one frame per sending tick, of the last MAX_DELAY + 1 */

/** Frames arriving at one tick, in the order sent. */
typedef struct {
    ecu_can_frame_t frame[PER_SLOT];
    size_t n;
} slot_t;

/** The valve driver: the newest command received and its age. */
typedef struct {
    float u;
    uint16_t age;
    bool have;
} valve_t;

static const float setpoints[TICKS / SEGMENT] = { 0.01f, 0.015f, 0.01f };

/* Deterministic pseudo-random numbers (a 32-bit LCG). */
static uint32_t lcg(uint32_t *s)
{
    *s = *s * 1664525u + 1013904223u;
    return *s >> 8;
}

/* One hop: lost, or queued for its arrival tick behind the frames sent before it. */
static void bus_send(slot_t *ring, uint32_t k, const ecu_can_frame_t *f, uint32_t *seed)
{
    if (lcg(seed) % LOSS_ONE_IN != 0u) {
        slot_t *s = &ring[(k + lcg(seed) % (MAX_DELAY + 1u)) % SLOTS];
        s->frame[s->n] = *f;
        s->n++;
    }
}

/* The sensor's frame of y(k); false (no frame) when y is outside the signal's range. */
static bool sensor_frame(double y, uint32_t k, ecu_can_frame_t *f)
{
    struct dq250_can_clutch_sensor_t m;
    const float yf = (float)y;
    int n;

    if (!dq250_can_clutch_sensor_piston_pos_is_in_phys_range(yf)) {
        return false;
    }
    m.piston_pos = dq250_can_clutch_sensor_piston_pos_encode(yf);
    m.sample_index = (uint8_t)(k & 0xFFu);
    f->id = DQ250_CAN_CLUTCH_SENSOR_FRAME_ID;
    (void)memset(f->data, 0, sizeof(f->data));
    n = dq250_can_clutch_sensor_pack(f->data, &m, sizeof(f->data));
    f->dlc = (n > 0) ? (uint8_t)n : 0u;
    return true;
}

/* The valve driver at tick k: the newest command of the frames arriving now, by sample index. */
static void valve_receive(valve_t *v, uint32_t k, const slot_t *s)
{
    size_t i;

    if (v->age < UINT16_MAX) {
        v->age++;
    }
    for (i = 0u; i < s->n; ++i) {
        const ecu_can_frame_t *f = &s->frame[i];
        struct dq250_can_clutch_valve_cmd_t m;
        if ((f->id == DQ250_CAN_CLUTCH_VALVE_CMD_FRAME_ID) && (f->dlc == DQ250_CAN_CLUTCH_VALVE_CMD_LENGTH) &&
            (dq250_can_clutch_valve_cmd_unpack(&m, f->data, f->dlc) == 0)) {
            const uint8_t age = (uint8_t)((uint8_t)(k & 0xFFu) - m.sample_index);
            if (!v->have || (age < v->age)) {
                v->u = dq250_can_clutch_valve_cmd_valve_voltage_decode(m.valve_voltage);
                v->age = age;
                v->have = true;
            }
        }
    }
}

/* One log row; a real widened to double and printed with %a is exact. */
static void log_row(FILE *log, uint32_t k, const ecu_task_t *task)
{
    (void)fprintf(log, "%lu,%a,%a,%u,%u,%a,%lu\n", (unsigned long)k, (double)task->in.y, (double)task->in.r,
                  (unsigned)task->in.tau, task->in.new_measurement ? 1u : 0u, (double)task->last.u,
                  (unsigned long)task->last.status);
}

static unsigned long long real_bits(clutch_gpc_real_t v)
{
    unsigned char b[8] = { 0u };
    uint32_t b32;
    uint64_t b64;

    (void)memcpy(b, &v, sizeof(v));
    (void)memcpy(&b32, b, sizeof(b32));
    (void)memcpy(&b64, b, sizeof(b64));
    return (sizeof(v) == sizeof(b32)) ? (unsigned long long)b32 : (unsigned long long)b64;
}

static unsigned long long double_bits(double v)
{
    uint64_t b;
    (void)memcpy(&b, &v, sizeof(b));
    return (unsigned long long)b;
}

static unsigned long float_bits(float v)
{
    uint32_t b;
    (void)memcpy(&b, &v, sizeof(b));
    return (unsigned long)b;
}

int main(int argc, char **argv)
{
    static ecu_task_t task;
    static slot_t to_ecu[SLOTS];    /* sensor -> ECU */
    static slot_t to_valve[SLOTS];  /* ECU -> valve driver */
    valve_t valve = { 0.0f, 0u, false };
    double y1 = 0.0, y2 = 0.0, u1 = 0.0, u2 = 0.0;  /* plant history */
    uint32_t seed = 12345u;
    uint32_t k, n_sat = 0u, n_missing = 0u, n_clamped = 0u, n_nonfinite = 0u, n_sent = 0u, n_range = 0u;
    bool trace = false;
    const char *log_path = NULL;
    FILE *log = NULL;
    int i;
    clutch_gpc_real_t r = (clutch_gpc_real_t)setpoints[0];
    double u_lo = 1e9, u_hi = -1e9;
    double y = 0.0;

    for (i = 1; i < argc; ++i) {
        if (strcmp(argv[i], "--trace") == 0) {
            trace = true;
        } else if ((strcmp(argv[i], "--log") == 0) && ((i + 1) < argc)) {
            ++i;
            log_path = argv[i];
        } else {
            (void)fprintf(stderr, "usage: %s [--trace] [--log FILE]\n", argv[0]);
            return 2;
        }
    }
    if (log_path != NULL) {
        log = fopen(log_path, "w");
        if (log == NULL) {
            (void)fprintf(stderr, "%s: cannot write\n", log_path);
            return 2;
        }
        (void)fputs("k,y,r,tau,new_measurement,u,status\n", log);
    }

    ecu_task_init(&task);
    for (k = 0u; k < TICKS; ++k) {
        slot_t *arriving = &to_ecu[k % SLOTS];
        ecu_can_frame_t frame;
        ecu_can_frame_t cmd;
        double u;

        /* Plant, eq. (11): A y(k) = B u(k-1), u the voltage the valve driver applied. */
        y = 1.781 * y1 - 0.8039 * y2 + 3.312e-5 * u1 + 1.22e-4 * u2;
        y2 = y1;
        y1 = y;

        if (sensor_frame(y, k, &frame)) {
            bus_send(to_ecu, k, &frame, &seed);
        } else {
            n_range++;
        }

        r = (clutch_gpc_real_t)setpoints[k / SEGMENT];
        ecu_task_1ms(&task, arriving->frame, arriving->n, r, &cmd);
        arriving->n = 0u;
        n_sent += (cmd.dlc != 0u) ? 1u : 0u;
        bus_send(to_valve, k, &cmd, &seed);

        valve_receive(&valve, k, &to_valve[k % SLOTS]);
        to_valve[k % SLOTS].n = 0u;
        u = valve.have ? (double)valve.u : 0.0;
        u2 = u1;
        u1 = u;

        if (trace) {
            printf("T %lu %016llx %0*llx %08lx %lu %lu\n", (unsigned long)k, double_bits(y),
                   (int)(2u * sizeof(clutch_gpc_real_t)), real_bits(task.last.u), float_bits(valve.have ? valve.u : 0.0f),
                   (unsigned long)task.last.status, (unsigned long)task.last.delay);
        }
        if (log != NULL) {
            log_row(log, k, &task);
        }
        u_lo = u < u_lo ? u : u_lo;
        u_hi = u > u_hi ? u : u_hi;
        n_sat += (task.last.status & CLUTCH_GPC_STATUS_SATURATED) != 0u;
        n_missing += (task.last.status & CLUTCH_GPC_STATUS_MEASUREMENT_MISSING) != 0u;
        n_clamped += (task.last.status & CLUTCH_GPC_STATUS_DELAY_CLAMPED) != 0u;
        n_nonfinite += (task.last.status & CLUTCH_GPC_STATUS_NONFINITE_INPUT) != 0u;
    }
    if ((log != NULL) && (fclose(log) != 0)) {
        (void)fprintf(stderr, "%s: write failed\n", log_path);
        return 2;
    }
    printf("ticks %u writes %u y %.6f r %.6f u %.4f u_range [%.4f, %.4f] delay %u\n", (unsigned)TICKS,
           (unsigned)n_sent, y, (double)r, u1, u_lo, u_hi, (unsigned)task.last.delay);
    printf("sensor values out of the signal's range: %u\n", (unsigned)n_range);
    printf("status counts: saturated %u missing %u clamped %u nonfinite %u\n", (unsigned)n_sat,
           (unsigned)n_missing, (unsigned)n_clamped, (unsigned)n_nonfinite);
    if (n_sent != TICKS || u_lo < 0.0 || u_hi > 12.0 || n_nonfinite != 0u || n_range != 0u ||
        !(y > 0.0099 && y < 0.0101)) {
        printf("FAIL\n");
        return 1;
    }
    printf("OK\n");
    return 0;
}
