/* Reset, vector table and fault handlers for the STM32F405 (82 peripheral interrupts). */
#include <stdint.h>

#include "platform.h"
#include "regs.h"

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _estack;
extern int main(void);

void Reset_Handler(void);
void Default_Handler(void);
void HardFault_Handler(void);
void SysTick_Handler(void);
void USART1_IRQHandler(void);

/* Unused exceptions and interrupts stop here (with the outputs silent). */
void Default_Handler(void)
{
    pwm_silence();
    for (;;) {
    }
}

void HardFault_Handler(void) __attribute__((alias("Default_Handler")));

#define N_IRQ 82
typedef void (*vector_t)(void);

/* Every interrupt to Default_Handler, then the ones used overridden. */
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Woverride-init"
__attribute__((section(".isr_vector"), used))
static const vector_t vectors[16 + N_IRQ] = {
    [0] = (vector_t)&_estack,
    [1] = Reset_Handler,
    [2] = Default_Handler,      /* NMI */
    [3] = HardFault_Handler,
    [4] = Default_Handler,      /* MemManage */
    [5] = Default_Handler,      /* BusFault */
    [6] = Default_Handler,      /* UsageFault */
    [11] = Default_Handler,     /* SVCall */
    [12] = Default_Handler,     /* DebugMonitor */
    [14] = Default_Handler,     /* PendSV */
    [15] = SysTick_Handler,
    [16 ... 16 + N_IRQ - 1] = Default_Handler,
    [16 + USART1_IRQn] = USART1_IRQHandler,
};
#pragma GCC diagnostic pop

void Reset_Handler(void)
{
    /* FPU first: the library is built for the hard-float ABI, and any code from here on may
       use the FP registers. CP10 and CP11 full access. */
    SCB_CPACR |= 0xFu << 20;
    __asm volatile("dsb\n isb" ::: "memory");

    SCB_VTOR = (uint32_t)vectors;

    uint32_t *src = &_sidata;
    for (uint32_t *dst = &_sdata; dst < &_edata;) {
        *dst++ = *src++;
    }
    for (uint32_t *dst = &_sbss; dst < &_ebss;) {
        *dst++ = 0;
    }

    main();
    for (;;) {
    }
}
