/* The board's drivers: clock, time, USART1 (the host link) and TIM3 (four motor outputs).
 *
 * Built with HILRIG_QEMU=1 (the default) for QEMU's netduinoplus2 machine, HILRIG_QEMU=0 for a
 * physical board; platform.c says what differs. This file is the seam a user's own HAL code
 * replaces. */
#ifndef STM32F405_PLATFORM_H
#define STM32F405_PLATFORM_H

#include <stdint.h>

#ifndef HILRIG_QEMU
#define HILRIG_QEMU 1
#endif

/* Core clock: SysTick (and the DWT cycle counter) count at this rate, under QEMU too. */
#define SYSCLK_HZ 168000000u

/* Clock tree (hardware: HSE 8 MHz -> PLL -> 168 MHz; QEMU: nothing to do). */
void clock_init(void);

/* SysTick at 1 kHz from the core clock (and DWT CYCCNT on hardware). */
void time_init(void);
/* Core-clock ticks since time_init. */
uint64_t time_ticks(void);
/* Microseconds since time_init. */
uint64_t time_now_us(void);
/* SysTick interrupts so far, wrapping: changes once a millisecond. Reads RAM only. */
uint32_t time_tick_count(void);
/* A free-running count for timing a piece of code: core cycles on hardware; under QEMU (whose
   DWT counter reads 0) the emulated clock in ns, which `-icount shift=0` makes an instruction
   count. Wraps; take differences. */
uint32_t time_cycles(void);

/* USART1 at 921600 8N1 on PA9 (TX) / PA10 (RX), receive interrupt enabled. */
void usart1_init(void);
/* Write bytes, waiting for the data register before each one (not under QEMU: see platform.c). */
void usart1_write(const uint8_t *bytes, uint32_t len);
/* Bytes the receive interrupt has taken so far, wrapping. Reads RAM only. */
uint32_t usart1_rx_count(void);
/* Frame delimiters (0x00 bytes) received so far. */
uint32_t usart1_rx_frames(void);
/* Called from the USART1 interrupt with each received byte; the application defines it. */
void board_rx_byte(uint8_t byte);

/* TIM3 CH1-CH4 (PA6, PA7, PB0, PB1, AF2), 10 kHz edge-aligned PWM, every output low. */
void pwm_init(void);
/* Compare values for duties of pwm[i] / 65535. */
void pwm_set(const uint16_t pwm[4]);
/* Every output low, from any context: an ESC reads a silent line as signal loss. */
void pwm_silence(void);
/* TIM3 ticks per PWM period (84 MHz / 10 kHz) and the compare value for a duty. */
#define PWM_PERIOD_TICKS 8400u
static inline uint32_t ccr_from_pwm(uint16_t pwm)
{
    return ((uint32_t)pwm * PWM_PERIOD_TICKS + 65535u / 2) / 65535u;
}

#endif
