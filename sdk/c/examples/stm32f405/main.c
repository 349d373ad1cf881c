/* pd_board: the PD attitude controller of examples/common on the hilrig C SDK, on an STM32F405
 * (or QEMU's netduinoplus2).
 *
 * USART1's receive interrupt hands every byte to hilrig_rx_push; the main loop polls the SDK,
 * runs the controller on each sample event, replies, drives TIM3 from hilrig_outputs and
 * writes what hilrig_tx_take gives to USART1. Between rounds it waits for a frame or the next
 * SysTick (so the SDK's failsafe is checked every millisecond without traffic). */
#include <stdint.h>

#include "hilrig.h"
#include "pd.h"
#include "platform.h"

#ifndef HILRIG_BUILD_HASH
#define HILRIG_BUILD_HASH 0u
#endif

#ifndef HILRIG_CYCLES_SDK
#define HILRIG_CYCLES_SDK 0
#endif

#if HILRIG_CYCLES_SDK
/* Measurement build: time spent inside SDK calls, summed from one sample event to the next
   (one period: the polls that decoded the frame and checked the failsafe, the reply that
   encoded the answer, the take that handed it to the UART, the outputs), less the cost of
   reading the clock twice. The receive interrupt's hilrig_rx_push is not counted. */
static uint32_t sdk_spent, sdk_period, clock_cost;
#define SDK(call)                                                                            \
    __extension__({                                                                          \
        uint32_t t0_ = time_cycles();                                                        \
        __typeof__(call) r_ = (call);                                                        \
        uint32_t dt_ = time_cycles() - t0_;                                                  \
        sdk_spent += dt_ > clock_cost ? dt_ - clock_cost : 0u;                               \
        r_;                                                                                  \
    })
#else
#define SDK(call) (call)
#endif

/* The SDK's state: 2 KiB, 8-byte aligned (it is an array of uint64_t). */
static hilrig_board_t board;
static pd_t pd;
static uint16_t outputs[4];

void board_rx_byte(uint8_t byte)
{
    hilrig_rx_push(&board, &byte, 1);
}

/* Everything the SDK has queued, out of USART1. */
static void transmit(void)
{
    uint8_t buf[64];
    size_t n;
    while ((n = SDK(hilrig_tx_take(&board, buf, sizeof buf))) > 0) {
        usart1_write(buf, (uint32_t)n);
    }
}

/* TIM3 to what the SDK says the motors get now (the stop PWM while disarmed). Only changed
   compare values are written: under QEMU each register access takes the emulator's lock. */
static void drive_outputs(void)
{
    uint16_t pwm[4];
    if (SDK(hilrig_outputs(&board, pwm)) != HILRIG_OK) {
        return;
    }
    if (pwm[0] != outputs[0] || pwm[1] != outputs[1] || pwm[2] != outputs[2] ||
        pwm[3] != outputs[3]) {
        for (int i = 0; i < 4; i++) {
            outputs[i] = pwm[i];
        }
        pwm_set(outputs);
    }
}

/* One sample: estimator (or the true state), PD law and mixer, timed, then the answer. */
static void control_step(const hilrig_event_t *ev)
{
    hilrig_reply_t reply;
    uint32_t start = time_cycles();
    if (ev->kind == HILRIG_EVENT_IMU) {
        pd_imu(&pd, &ev->data.imu);
    } else {
        pd_state(&pd, &ev->data.state);
    }
    pd_control(&pd, hilrig_pwm_stop(&board), &reply);
    uint32_t spent = time_cycles() - start;
#if HILRIG_CYCLES_SDK
    spent = sdk_period;
#endif
    reply.cycles = spent > 0xffffu ? 0xffffu : (uint16_t)spent;
    SDK(hilrig_reply(&board, &reply));
}

static void handle(const hilrig_event_t *ev)
{
    switch (ev->kind) {
    case HILRIG_EVENT_IMU:
    case HILRIG_EVENT_STATE:
        control_step(ev);
        break;
    case HILRIG_EVENT_SET_VEHICLE:
        pd_set_vehicle(&pd, &ev->data.vehicle);
        break;
    case HILRIG_EVENT_RESET:
    case HILRIG_EVENT_NON_FINITE:
    case HILRIG_EVENT_SET_ESTIMATOR:
    case HILRIG_EVENT_SELECT_CONTROLLER:
        pd_reset(&pd);
        break;
    default:
        /* Arm, disarm, e-stop, failsafe: the SDK already drives the outputs and the status
           byte; the PD law has no integrator to clear. New gains are not used: the PD law
           has its own (pd.h). */
        break;
    }
}

int main(void)
{
    clock_init();
    pwm_init();
    time_init();
    pd_init(&pd);
#if HILRIG_CYCLES_SDK
    {
        uint32_t a = time_cycles();
        uint32_t b = time_cycles();
        clock_cost = b - a;
    }
#endif

    const hilrig_info_t info = {
        .board_kind = HILRIG_QEMU ? 1 : 2, /* qemu : stm32 */
        .firmware_version = {0, 1, 0},
        .build_hash = HILRIG_BUILD_HASH,
        .controllers = 1u << HILRIG_CONTROLLER_BOARD, /* its own PD law */
    };
    /* Before the receive interrupt is enabled: the one SDK call that must not race it. */
    if (hilrig_init(&board, &info) != HILRIG_OK) {
        for (;;) {
        }
    }
    usart1_init();
    drive_outputs();
    transmit(); /* Hello */

    for (;;) {
        /* Counted before polling, so a frame that ends during the round ends the wait. A frame
           is decoded when its delimiter is in, so the loop wakes per frame (or per SysTick,
           for the failsafe), not per byte. */
        uint32_t rx_seen = usart1_rx_frames();
        uint32_t tick_seen = time_tick_count();
        hilrig_event_t ev;
        while (SDK(hilrig_poll(&board, time_now_us(), &ev))) {
#if HILRIG_CYCLES_SDK
            if (ev.kind == HILRIG_EVENT_IMU || ev.kind == HILRIG_EVENT_STATE) {
                sdk_period = sdk_spent;
                sdk_spent = 0;
            }
#endif
            handle(&ev);
        }
        drive_outputs();
        transmit();
        /* Wait on RAM, not a peripheral register: under QEMU a loop of register reads starves
           the I/O thread that delivers the bytes. (A physical board could sleep in WFI.) */
        while (usart1_rx_frames() == rx_seen && time_tick_count() == tick_seen) {
        }
    }
}
