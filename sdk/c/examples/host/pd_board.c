/*
 * A hilrig board on a host: the link is stdin (host -> board) and stdout (board -> host),
 * a pipe or a raw pseudo-terminal; diagnostics go to stderr. The control law is pd.c.
 *
 * Main loop: wait up to 1 ms for bytes -> hilrig_rx_push -> hilrig_poll until it has nothing
 * -> answer each sample with pd.c and hilrig_reply -> write hilrig_tx_take's bytes. Exits 0
 * when stdin reaches end of file (after sending what is left), 1 on an I/O error.
 *
 *   cc -std=c11 -Wall -Wextra -Werror -O2 -I../../include -I../common \
 *      -o pd_board pd_board.c ../common/pd.c ../../../../target/debug/libhilrig.a \
 *      -lm -lpthread -ldl
 */
#define _POSIX_C_SOURCE 200809L

#include <errno.h>
#include <poll.h>
#include <stdio.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "hilrig.h"
#include "pd.h"

/* Static storage: the SDK allocates nothing. */
static hilrig_board_t board;
static pd_t pd;

static uint64_t now_us(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000u + (uint64_t)ts.tv_nsec / 1000u;
}

static int write_all(int fd, const uint8_t *p, size_t n)
{
    while (n > 0) {
        ssize_t w = write(fd, p, n);
        if (w < 0) {
            if (errno == EINTR || errno == EAGAIN) {
                continue;
            }
            perror("pd_board: write");
            return -1;
        }
        p += w;
        n -= (size_t)w;
    }
    return 0;
}

static int flush_tx(void)
{
    uint8_t buf[256];
    size_t n;
    while ((n = hilrig_tx_take(&board, buf, sizeof buf)) > 0) {
        if (write_all(STDOUT_FILENO, buf, n) != 0) {
            return -1;
        }
    }
    return 0;
}

static void answer(void)
{
    hilrig_reply_t reply;
    pd_control(&pd, hilrig_pwm_stop(&board), &reply);
    int rc = hilrig_reply(&board, &reply);
    if (rc != HILRIG_OK) {
        fprintf(stderr, "pd_board: hilrig_reply: %d\n", rc);
    }
}

static void handle(const hilrig_event_t *ev)
{
    switch (ev->kind) {
    case HILRIG_EVENT_IMU:
        pd_imu(&pd, &ev->data.imu);
        answer();
        break;
    case HILRIG_EVENT_STATE:
        pd_state(&pd, &ev->data.state);
        answer();
        break;
    case HILRIG_EVENT_ARM:
        fprintf(stderr, "pd_board: armed\n");
        break;
    case HILRIG_EVENT_DISARM:
        fprintf(stderr, "pd_board: disarmed\n");
        break;
    case HILRIG_EVENT_EMERGENCY_STOP:
        fprintf(stderr, "pd_board: emergency stop\n");
        break;
    case HILRIG_EVENT_EMERGENCY_STOP_CLEARED:
        fprintf(stderr, "pd_board: emergency stop cleared\n");
        break;
    case HILRIG_EVENT_FAILSAFE:
        fprintf(stderr, "pd_board: failsafe after %u ms without a sample\n",
                (unsigned)ev->data.failsafe.timeout_ms);
        break;
    case HILRIG_EVENT_RESET:
    case HILRIG_EVENT_NON_FINITE:
        fprintf(stderr, "pd_board: %s, estimate forgotten\n",
                ev->kind == HILRIG_EVENT_RESET ? "reset" : "non-finite number");
        pd_reset(&pd);
        break;
    case HILRIG_EVENT_SET_VEHICLE: {
        const hilrig_vehicle_t *v = &ev->data.vehicle;
        fprintf(stderr, "pd_board: vehicle %.3f kg, J = %.3g %.3g %.3g kg m^2, stop PWM %u\n",
                (double)v->mass_kg, (double)v->inertia_kg_m2[0], (double)v->inertia_kg_m2[1],
                (double)v->inertia_kg_m2[2], (unsigned)v->pwm_stop);
        pd_set_vehicle(&pd, v);
        break;
    }
    case HILRIG_EVENT_SET_ESTIMATOR:
        fprintf(stderr, "pd_board: estimator mode %u\n", (unsigned)ev->data.estimator.mode);
        pd_reset(&pd);
        break;
    case HILRIG_EVENT_SET_SENSOR_SCALE:
        fprintf(stderr, "pd_board: sensor scale %u dps, %u g\n",
                (unsigned)ev->data.sensor_scale.gyro_dps,
                (unsigned)ev->data.sensor_scale.accel_g);
        break;
    default:
        /* Controller choice and gains of the board's own controllers do not apply to pd.c. */
        break;
    }
}

static void service(void)
{
    hilrig_event_t ev;
    while (hilrig_poll(&board, now_us(), &ev)) {
        handle(&ev);
    }
}

int main(void)
{
    /* Its own law, none of the paper's: it offers controller index 3, `board`. */
    const hilrig_info_t info = {
        .board_kind = 0,
        .firmware_version = {0, 1, 0},
        .build_hash = 0,
        .controllers = 1u << HILRIG_CONTROLLER_BOARD, /* its own PD law */
    };
    int rc = hilrig_init(&board, &info);
    if (rc != HILRIG_OK) {
        fprintf(stderr, "pd_board: hilrig_init: %d\n", rc);
        return 1;
    }
    pd_init(&pd);
    if (flush_tx() != 0) {
        return 1;
    }
    uint8_t buf[512];
    for (;;) {
        struct pollfd p = {.fd = STDIN_FILENO, .events = POLLIN};
        int ready = poll(&p, 1, 1);
        if (ready < 0) {
            if (errno == EINTR) {
                continue;
            }
            perror("pd_board: poll");
            return 1;
        }
        bool eof = false;
        if (ready > 0) {
            ssize_t n = read(STDIN_FILENO, buf, sizeof buf);
            if (n == 0) {
                eof = true;
            } else if (n < 0) {
                if (errno != EINTR && errno != EAGAIN) {
                    perror("pd_board: read");
                    return 1;
                }
            } else {
                /* Push it all: what the ring cannot take yet goes in after a poll loop. */
                size_t off = 0;
                while (off < (size_t)n) {
                    off += hilrig_rx_push(&board, buf + off, (size_t)n - off);
                    service();
                    if (flush_tx() != 0) {
                        return 1;
                    }
                }
            }
        }
        service();
        if (flush_tx() != 0) {
            return 1;
        }
        if (eof) {
            hilrig_stats_t s;
            hilrig_stats(&board, &s);
            fprintf(stderr,
                    "pd_board: end of input; frames %u ok, %u bad; unanswered %u, "
                    "rx dropped %u, tx dropped %u\n",
                    (unsigned)s.frames_ok, (unsigned)s.frames_bad, (unsigned)s.unanswered_samples,
                    (unsigned)s.rx_dropped_bytes, (unsigned)s.tx_dropped_frames);
            return 0;
        }
    }
}
