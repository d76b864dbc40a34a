/**
 * @file ecu_task.h
 * @brief Example integration: the 1 ms control task of a clutch ECU around the
 *        generated controller (generated_c/clutch_gpc.h), with its CAN frames
 *        packed and unpacked by the C that `codegen can-c` generates from
 *        configs/dq250.dbc (can/dq250_can.h).
 */
#ifndef ECU_TASK_H
#define ECU_TASK_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "clutch_gpc.h"

/** A classic CAN data frame as the CAN driver hands it over (received) or takes it (to send). */
typedef struct {
    uint32_t id;       /**< 11-bit identifier */
    uint8_t dlc;       /**< number of data bytes, 0..8 */
    uint8_t data[8];   /**< payload; bytes from dlc on are 0 in frames the task sends */
} ecu_can_frame_t;

/** State of the control task: one controller instance and the held measurement. */
typedef struct {
    clutch_gpc_instance_t gpc;   /**< the controller */
    clutch_gpc_real_t held_y;    /**< newest measurement received so far [m] (decoded CLUTCH_SENSOR.PISTON_POS) */
    uint16_t held_age;           /**< its age in samples (saturates at 65535): the controller's tau */
    bool have_frame;             /**< held_y is valid (a sensor frame arrived since init) */
    uint16_t now;                /**< this task's sample counter (mod 2^16), same clock as the sensor */
    clutch_gpc_in_t in;          /**< inputs of the last step (for diagnostics and the log `codegen verify --log` checks) */
    clutch_gpc_out_t last;       /**< outputs of the last step (for diagnostics) */
} ecu_task_t;

/**
 * @brief Initialise the task and its controller at the design's operating point.
 * @param[out] task task state
 */
void ecu_task_init(ecu_task_t *task);

/**
 * @brief The 1 ms task: take the sensor frames received since the last tick, run one
 *        controller step and encode the voltage into the command frame.
 *
 * Of the received frames, those with the CLUTCH_SENSOR identifier and length are decoded;
 * the newest by sample index is held if it is newer than the held one (frames may overtake
 * each other or arrive twice). Its age is (now - SAMPLE_INDEX) mod 256: the network delays
 * a frame by far fewer than 256 samples (the CAN bound is a few). Other frames are ignored.
 *
 * @param[in,out] task task state
 * @param[in] rx frames received since the last tick (may be NULL when n_rx is 0)
 * @param[in] n_rx number of frames in rx
 * @param[in] setpoint desired piston displacement [m]
 * @param[out] tx the CLUTCH_VALVE_CMD frame to send this tick
 */
void ecu_task_1ms(ecu_task_t *task, const ecu_can_frame_t *rx, size_t n_rx, clutch_gpc_real_t setpoint,
                  ecu_can_frame_t *tx);

#endif /* ECU_TASK_H */
