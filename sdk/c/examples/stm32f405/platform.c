/* Register-level drivers for the STM32F405, as hilrig's Rust image sets the board up.
 *
 * What differs under QEMU (HILRIG_QEMU=1), whose netduinoplus2 machine models the core
 * (NVIC, SysTick), USART1-6 and TIM2-5 but not RCC, FLASH, PWR or DWT:
 *  - RCC reads 0 there, so waiting for HSE or PLL ready would hang: the reset HSI is kept.
 *    QEMU's SysTick counts its fixed 168 MHz model of the core clock whatever RCC says.
 *  - DWT CYCCNT reads 0: time_cycles() is the emulated clock in ns, from SysTick.
 *  - The USART transmits synchronously (TXE is always set) and every SR read wakes QEMU's I/O
 *    thread, so transmit does not poll SR and the receive interrupt reads only DR.
 *  - TIM3 holds its registers (the host reads the compare values back) but drives no pin. */
#include "platform.h"

#include "regs.h"

/* ---- clock ---------------------------------------------------------------------------- */

/* USART1's bus clock: APB2 = 84 MHz on hardware; the QEMU image keeps the 16 MHz HSI (the
   emulated USART ignores BRR, so this only matters if that image runs on silicon). */
#if HILRIG_QEMU
#define APB2_HZ 16000000u
#else
#define APB2_HZ 84000000u
#endif

#if HILRIG_QEMU
void clock_init(void) {}
#else
void clock_init(void)
{
    RCC_CR |= RCC_CR_HSEON;
    while (!(RCC_CR & RCC_CR_HSERDY)) {
    }
    /* Voltage scale 1, required above 144 MHz. */
    RCC_APB1ENR |= RCC_APB1ENR_PWREN;
    PWR_CR |= PWR_CR_VOS;
    /* VCO = 8 MHz / M 4 * N 168 = 336 MHz; SYSCLK = VCO / P 2 = 168 MHz; USB = VCO / Q 7. */
    const uint32_t fields = 0x3fu | (0x1ffu << 6) | (3u << 16) | (1u << 22) | (0xfu << 24);
    const uint32_t value = 4u | (168u << 6) | (1u << 22) | (7u << 24);
    RCC_PLLCFGR = (RCC_PLLCFGR & ~fields) | value;
    RCC_CR |= RCC_CR_PLLON;
    while (!(RCC_CR & RCC_CR_PLLRDY)) {
    }
    /* 5 wait states at 168 MHz and 2.7-3.6 V; prefetch, instruction and data caches on. */
    FLASH_ACR = 5u | (1u << 8) | (1u << 9) | (1u << 10);
    while ((FLASH_ACR & 0xfu) != 5u) {
    }
    /* AHB /1, APB1 /4 (42 MHz, timers 84), APB2 /2 (84 MHz), then SYSCLK from the PLL. */
    RCC_CFGR = (4u << 13) | (5u << 10);
    RCC_CFGR = (RCC_CFGR & ~3u) | 2u;
    while (((RCC_CFGR >> 2) & 3u) != 2u) {
    }
}
#endif

/* ---- time ----------------------------------------------------------------------------- */

#define TICKS_PER_MS (SYSCLK_HZ / 1000u)

static volatile uint64_t millis;     /* written by SysTick_Handler only */
static volatile uint32_t tick_count; /* the same count, wrapping, readable without masking */

void SysTick_Handler(void)
{
    millis = millis + 1;
    tick_count = tick_count + 1;
}

void time_init(void)
{
    SYST_RVR = TICKS_PER_MS - 1;
    SYST_CVR = 0;
    SYST_CSR = SYST_CSR_CLKSOURCE | SYST_CSR_TICKINT | SYST_CSR_ENABLE;
#if !HILRIG_QEMU
    DEMCR |= DEMCR_TRCENA;
    DWT_LAR = 0xC5ACCE55u;
    DWT_CYCCNT = 0;
    DWT_CTRL |= 1u;
#endif
}

uint64_t time_ticks(void)
{
    uint32_t primask = irq_save();
    uint64_t ms = millis;
    uint32_t val = SYST_CVR;
    /* A wrap not yet counted (the interrupt is held off) shows as a pending SysTick; the value
       read before noticing it may predate the wrap, so read it again. */
    if (SCB_ICSR & SCB_ICSR_PENDSTSET) {
        val = SYST_CVR;
        ms += 1;
    }
    irq_restore(primask);
    return ms * TICKS_PER_MS + (TICKS_PER_MS - 1u - val);
}

uint64_t time_now_us(void)
{
    return time_ticks() / (SYSCLK_HZ / 1000000u);
}

uint32_t time_tick_count(void)
{
    return tick_count;
}

uint32_t time_cycles(void)
{
#if HILRIG_QEMU
    /* ns = ticks * 1000 / 168 = ticks * 125 / 21; truncating the monotonic 64-bit value keeps
       wrapping differences right. */
    return (uint32_t)(time_ticks() * 125u / 21u);
#else
    return DWT_CYCCNT;
#endif
}

/* ---- USART1 --------------------------------------------------------------------------- */

#define BAUD 921600u

static volatile uint32_t rx_count;
/* Frame delimiters (0x00) received: the main loop wakes per frame, not per byte. */
static volatile uint32_t rx_frames;

void usart1_init(void)
{
    RCC_AHB1ENR |= RCC_AHB1ENR_GPIOAEN;
    RCC_APB2ENR |= RCC_APB2ENR_USART1EN;
    /* PA9, PA10: alternate function 7, high speed; pull-up on RX so an unplugged line idles
       high instead of producing framing-error noise. */
    GPIO_MODER(GPIOA_BASE) = (GPIO_MODER(GPIOA_BASE) & ~(0xfu << 18)) | (0xau << 18);
    GPIO_OSPEEDR(GPIOA_BASE) |= 0xfu << 18;
    GPIO_PUPDR(GPIOA_BASE) = (GPIO_PUPDR(GPIOA_BASE) & ~(3u << 20)) | (1u << 20);
    GPIO_AFRH(GPIOA_BASE) = (GPIO_AFRH(GPIOA_BASE) & ~(0xffu << 4)) | (0x77u << 4);

    /* Oversampling by 16: BRR = f / baud as 12.4 fixed point, rounded (84 MHz: 0x5b). */
    USART1_BRR = (APB2_HZ + BAUD / 2) / BAUD;
    USART1_CR2 = 0;
    USART1_CR3 = 0;
    USART1_CR1 = USART_CR1_UE | USART_CR1_TE | USART_CR1_RE | USART_CR1_RXNEIE;
    NVIC_ISER(USART1_IRQn / 32) = 1u << (USART1_IRQn % 32);
}

void usart1_write(const uint8_t *bytes, uint32_t len)
{
    for (uint32_t i = 0; i < len; i++) {
#if !HILRIG_QEMU
        while (!(USART1_SR & USART_SR_TXE)) {
        }
#endif
        USART1_DR = bytes[i];
    }
}

uint32_t usart1_rx_count(void)
{
    return rx_count;
}

uint32_t usart1_rx_frames(void)
{
    return rx_frames;
}

void USART1_IRQHandler(void)
{
#if HILRIG_QEMU
    /* QEMU raises this interrupt for RXNE only and models no line errors: DR alone. */
    uint8_t byte = (uint8_t)USART1_DR;
    board_rx_byte(byte);
    rx_count = rx_count + 1;
    if (byte == 0u) {
        rx_frames = rx_frames + 1;
    }
#else
    /* Reading SR then DR clears RXNE and any overrun, framing or noise flag. */
    uint32_t sr = USART1_SR;
    uint8_t byte = (uint8_t)USART1_DR;
    if (sr & USART_SR_RXNE) {
        board_rx_byte(byte);
        rx_count = rx_count + 1;
        if (byte == 0u) {
            rx_frames = rx_frames + 1;
        }
    }
#endif
}

/* ---- TIM3 PWM ------------------------------------------------------------------------- */

void pwm_init(void)
{
    RCC_AHB1ENR |= RCC_AHB1ENR_GPIOAEN | RCC_AHB1ENR_GPIOBEN;
    RCC_APB1ENR |= RCC_APB1ENR_TIM3EN;
    /* PA6, PA7, PB0, PB1: alternate function 2, high speed. */
    GPIO_MODER(GPIOA_BASE) = (GPIO_MODER(GPIOA_BASE) & ~(0xfu << 12)) | (0xau << 12);
    GPIO_OSPEEDR(GPIOA_BASE) |= 0xfu << 12;
    GPIO_AFRL(GPIOA_BASE) = (GPIO_AFRL(GPIOA_BASE) & ~(0xffu << 24)) | (0x22u << 24);
    GPIO_MODER(GPIOB_BASE) = (GPIO_MODER(GPIOB_BASE) & ~0xfu) | 0xau;
    GPIO_OSPEEDR(GPIOB_BASE) |= 0xfu;
    GPIO_AFRL(GPIOB_BASE) = (GPIO_AFRL(GPIOB_BASE) & ~0xffu) | 0x22u;

    /* 84 MHz timer clock, /1, 8400 ticks: 10 kHz, so a duty of d % is a d us pulse. */
    TIM3_PSC = 0;
    TIM3_ARR = PWM_PERIOD_TICKS - 1;
    for (uint32_t ch = 0; ch < 4; ch++) {
        TIM3_CCR(ch) = 0;
    }
    /* PWM mode 1 (high while CNT < CCR) with preload: a new compare value takes effect at the
       next period, so no pulse is cut short or doubled. */
    const uint32_t oc = (6u << 4) | (1u << 3);
    TIM3_CCMR1 = oc | (oc << 8);
    TIM3_CCMR2 = oc | (oc << 8);
    TIM3_CCER = (1u << 0) | (1u << 4) | (1u << 8) | (1u << 12);
    TIM3_EGR = TIM_EGR_UG;
    TIM3_CR1 = TIM_CR1_ARPE | TIM_CR1_CEN;
}

void pwm_set(const uint16_t pwm[4])
{
    for (uint32_t ch = 0; ch < 4; ch++) {
        TIM3_CCR(ch) = ccr_from_pwm(pwm[ch]);
    }
}

void pwm_silence(void)
{
    for (uint32_t ch = 0; ch < 4; ch++) {
        TIM3_CCR(ch) = 0;
    }
}
