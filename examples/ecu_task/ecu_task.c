/**
 * @file ecu_task.c
 * @brief The 1 ms task: CAN sensor frame in, controller step, CAN command frame out.
 */
#include "ecu_task.h"

#include <string.h>

#include "dq250_can.h"

void ecu_task_init(ecu_task_t *task)
{
    clutch_gpc_init(&task->gpc);
    task->held_y = (clutch_gpc_real_t)0;
    task->held_age = 0u;
    task->have_frame = false;
    task->now = 0u;
    task->in.y = (clutch_gpc_real_t)0;
    task->in.r = (clutch_gpc_real_t)0;
    task->in.tau = 0u;
    task->in.new_measurement = false;
    task->last.u = (clutch_gpc_real_t)0;
    task->last.delay = 0u;
    task->last.row = 0u;
    task->last.status = 0u;
}

/* Hold the newest sensor frame of rx[0..n_rx-1] that is newer than the held one; true if one was. */
static bool take_measurements(ecu_task_t *task, const ecu_can_frame_t *rx, size_t n_rx)
{
    const uint8_t now8 = (uint8_t)(task->now & 0xFFu);
    bool fresh = false;
    size_t i;

    for (i = 0u; i < n_rx; ++i) {
        struct dq250_can_clutch_sensor_t m;
        if ((rx[i].id == DQ250_CAN_CLUTCH_SENSOR_FRAME_ID) && (rx[i].dlc == DQ250_CAN_CLUTCH_SENSOR_LENGTH) &&
            (dq250_can_clutch_sensor_unpack(&m, rx[i].data, rx[i].dlc) == 0)) {
            const uint8_t age = (uint8_t)(now8 - m.sample_index);
            if (!task->have_frame || (age < task->held_age)) {
                task->held_y = (clutch_gpc_real_t)dq250_can_clutch_sensor_piston_pos_decode(m.piston_pos);
                task->held_age = age;
                task->have_frame = true;
                fresh = true;
            }
        }
    }
    return fresh;
}

void ecu_task_1ms(ecu_task_t *task, const ecu_can_frame_t *rx, size_t n_rx, clutch_gpc_real_t setpoint,
                  ecu_can_frame_t *tx)
{
    clutch_gpc_in_t *const in = &task->in;   /* kept in the task: the step's inputs are logged */
    struct dq250_can_clutch_valve_cmd_t cmd;
    int n;

    /* One sample later the held measurement is one sample older. */
    if (task->held_age < UINT16_MAX) {
        task->held_age++;
    }
    in->new_measurement = take_measurements(task, rx, n_rx);
    in->y = task->held_y;
    in->tau = task->held_age;
    in->r = setpoint;

    clutch_gpc_step(&task->gpc, in, &task->last);

    /* u is within [u_min, u_max], which the signal's range holds (codegen can-c checks it). */
    cmd.valve_voltage = dq250_can_clutch_valve_cmd_valve_voltage_encode((float)task->last.u);
    cmd.sample_index = (uint8_t)(task->now & 0xFFu);
    tx->id = DQ250_CAN_CLUTCH_VALVE_CMD_FRAME_ID;
    (void)memset(tx->data, 0, sizeof(tx->data));
    n = dq250_can_clutch_valve_cmd_pack(tx->data, &cmd, sizeof(tx->data));
    tx->dlc = (n > 0) ? (uint8_t)n : 0u;
    task->now = (uint16_t)(task->now + 1u);
}
