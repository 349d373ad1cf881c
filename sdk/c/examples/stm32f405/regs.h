/* The STM32F405 and Cortex-M4 registers this example touches (RM0090, ARMv7-M ARM), and only
 * those: a user's own HAL or the vendor's CMSIS headers replace this file. */
#ifndef STM32F405_REGS_H
#define STM32F405_REGS_H

#include <stdint.h>

#define REG32(addr) (*(volatile uint32_t *)(addr))

/* RCC */
#define RCC_BASE        0x40023800u
#define RCC_CR          REG32(RCC_BASE + 0x00)
#define RCC_PLLCFGR     REG32(RCC_BASE + 0x04)
#define RCC_CFGR        REG32(RCC_BASE + 0x08)
#define RCC_AHB1ENR     REG32(RCC_BASE + 0x30)
#define RCC_APB1ENR     REG32(RCC_BASE + 0x40)
#define RCC_APB2ENR     REG32(RCC_BASE + 0x44)
#define RCC_CR_HSEON    (1u << 16)
#define RCC_CR_HSERDY   (1u << 17)
#define RCC_CR_PLLON    (1u << 24)
#define RCC_CR_PLLRDY   (1u << 25)
#define RCC_AHB1ENR_GPIOAEN (1u << 0)
#define RCC_AHB1ENR_GPIOBEN (1u << 1)
#define RCC_APB1ENR_TIM3EN  (1u << 1)
#define RCC_APB1ENR_PWREN   (1u << 28)
#define RCC_APB2ENR_USART1EN (1u << 4)

/* FLASH interface, PWR */
#define FLASH_ACR       REG32(0x40023C00u)
#define PWR_CR          REG32(0x40007000u)
#define PWR_CR_VOS      (1u << 14)

/* GPIO */
#define GPIOA_BASE      0x40020000u
#define GPIOB_BASE      0x40020400u
#define GPIO_MODER(b)   REG32((b) + 0x00)
#define GPIO_OSPEEDR(b) REG32((b) + 0x08)
#define GPIO_PUPDR(b)   REG32((b) + 0x0C)
#define GPIO_AFRL(b)    REG32((b) + 0x20)
#define GPIO_AFRH(b)    REG32((b) + 0x24)

/* USART1 */
#define USART1_BASE     0x40011000u
#define USART1_SR       REG32(USART1_BASE + 0x00)
#define USART1_DR       REG32(USART1_BASE + 0x04)
#define USART1_BRR      REG32(USART1_BASE + 0x08)
#define USART1_CR1      REG32(USART1_BASE + 0x0C)
#define USART1_CR2      REG32(USART1_BASE + 0x10)
#define USART1_CR3      REG32(USART1_BASE + 0x14)
#define USART_SR_RXNE   (1u << 5)
#define USART_SR_TXE    (1u << 7)
#define USART_CR1_RE    (1u << 2)
#define USART_CR1_TE    (1u << 3)
#define USART_CR1_RXNEIE (1u << 5)
#define USART_CR1_UE    (1u << 13)
#define USART1_IRQn     37

/* TIM3 */
#define TIM3_BASE       0x40000400u
#define TIM3_CR1        REG32(TIM3_BASE + 0x00)
#define TIM3_EGR        REG32(TIM3_BASE + 0x14)
#define TIM3_CCMR1      REG32(TIM3_BASE + 0x18)
#define TIM3_CCMR2      REG32(TIM3_BASE + 0x1C)
#define TIM3_CCER       REG32(TIM3_BASE + 0x20)
#define TIM3_PSC        REG32(TIM3_BASE + 0x28)
#define TIM3_ARR        REG32(TIM3_BASE + 0x2C)
#define TIM3_CCR(ch)    REG32(TIM3_BASE + 0x34 + 4u * (ch)) /* ch 0..3 = CCR1..CCR4 */
#define TIM_CR1_CEN     (1u << 0)
#define TIM_CR1_ARPE    (1u << 7)
#define TIM_EGR_UG      (1u << 0)

/* Cortex-M4 system control space */
#define SYST_CSR        REG32(0xE000E010u)
#define SYST_RVR        REG32(0xE000E014u)
#define SYST_CVR        REG32(0xE000E018u)
#define SYST_CSR_ENABLE    (1u << 0)
#define SYST_CSR_TICKINT   (1u << 1)
#define SYST_CSR_CLKSOURCE (1u << 2) /* 1: the core clock */
#define NVIC_ISER(n)    REG32(0xE000E100u + 4u * (n))
#define SCB_ICSR        REG32(0xE000ED04u)
#define SCB_ICSR_PENDSTSET (1u << 26)
#define SCB_VTOR        REG32(0xE000ED08u)
#define SCB_CPACR       REG32(0xE000ED88u)
#define DEMCR           REG32(0xE000EDFCu)
#define DEMCR_TRCENA    (1u << 24)
#define DWT_CTRL        REG32(0xE0001000u)
#define DWT_CYCCNT      REG32(0xE0001004u)
#define DWT_LAR         REG32(0xE0001FB0u)

static inline uint32_t irq_save(void)
{
    uint32_t primask;
    __asm volatile("mrs %0, primask\n cpsid i" : "=r"(primask) : : "memory");
    return primask;
}

static inline void irq_restore(uint32_t primask)
{
    __asm volatile("msr primask, %0" : : "r"(primask) : "memory");
}

#endif
