/* Bring-up image for the platform layer alone (no SDK): a line on USART1 at boot, one line a
 * second with the time, and every received byte echoed back from the main loop. Proves the
 * startup code, the USART1 interrupt and SysTick time. */
#include <stdint.h>

#include "platform.h"

/* A one-producer (the interrupt), one-consumer (the main loop) byte ring. */
static volatile uint8_t ring[64];
static volatile uint32_t head, tail;

void board_rx_byte(uint8_t byte)
{
    if (head - tail < sizeof ring) {
        ring[head % sizeof ring] = byte;
        head = head + 1;
    }
}

static void put_str(const char *s)
{
    while (*s) {
        usart1_write((const uint8_t *)s++, 1);
    }
}

static void put_u64(uint64_t v)
{
    char digits[21];
    int n = 0;
    do {
        digits[n++] = (char)('0' + v % 10);
        v /= 10;
    } while (v);
    while (n) {
        usart1_write((const uint8_t *)&digits[--n], 1);
    }
}

/* Uses the FPU, so a missing CPACR write faults here rather than somewhere subtle. */
static volatile float fpu_check = 1.5f;

int main(void)
{
    clock_init();
    pwm_init();
    time_init();
    usart1_init();

    put_str("hilrig stm32f405 platform up, fpu ");
    put_u64((uint64_t)(fpu_check * fpu_check * 100.0f)); /* 225 */
    put_str(", t=");
    put_u64(time_now_us());
    put_str(" us\r\n");

    uint64_t next_s = 1;
    for (;;) {
        while (tail != head) {
            uint8_t b = ring[tail % sizeof ring];
            tail = tail + 1;
            usart1_write(&b, 1);
        }
        uint64_t now = time_now_us();
        if (now >= next_s * 1000000u) {
            put_str("\r\nt=");
            put_u64(now);
            put_str(" us, cycles=");
            put_u64(time_cycles());
            put_str(", rx=");
            put_u64(usart1_rx_count());
            put_str("\r\n");
            next_s++;
        }
        /* Wait on RAM, not on a peripheral register (see platform.c). */
        uint32_t tick = time_tick_count();
        while (tail == head && time_tick_count() == tick) {
        }
    }
}
