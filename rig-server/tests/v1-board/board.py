#!/usr/bin/env python3
"""A hilrig protocol version 1 board, as a board program (`--board exec:python3 board.py`).

Written from protocol/README.md (protocol version 1) alone, by someone who had not read the
Rust sources of the protocol, the firmware, the rig server or the SDK: it is the proof that the
README is a sufficient specification of a board's side of the conversation.

FROZEN: this board must not learn frames, commands, fields or enum variants added after
protocol version 1. Whatever a later host sends that version 1 did not define is, to this
board, what it is to any version 1 receiver: a frame of an unknown kind or a body that does not
parse, counted and dropped, never answered. Fix bugs against the version 1 text; do not extend.

Standard library only. stdin/stdout are the raw pty carrying the framed protocol; every
diagnostic goes to stderr.

Its law (`board`, controller index 3, the only one it offers): a quaternion PD towards level
(identity attitude), torque = J (-kp * 2 sgn(w) q_vec - kd * omega), on the host's `State`
(estimator truth) or on its own attitude estimate from `Imu` frames (estimator Madgwick: a
Mahony-style complementary filter, gyro integration corrected towards the accelerometer's
gravity with the estimator gain). The torque and the collective thrust for hover are mixed to
the four rotors with the parameters of `SetVehicle`; the README does not state the rotor layout,
so the layout below (MOTORS) is the one found by flying against the rig (see the comment there).
"""

import errno
import math
import os
import select
import struct
import sys
import time

PROTOCOL_VERSION = 1
FIRMWARE_VERSION = (1, 0, 0)
BOARD_KIND = 0  # Hello board index: 0 virtual, 1 qemu, 2 stm32; a program on a pty is virtual.
CONTROLLER_BOARD = 3  # the board's own law
CONTROLLERS_OFFERED = 1 << CONTROLLER_BOARD

# Kinds (low five bits of the header).
K_IMU, K_STATE, K_COMMAND = 0x01, 0x02, 0x03
K_ACTUATORS, K_ACK, K_NACK, K_HELLO, K_LOG = 0x11, 0x12, 0x13, 0x14, 0x15

# Command variant indices.
(
    C_PING,
    C_ARM,
    C_DISARM,
    C_ESTOP,
    C_CLEAR_ESTOP,
    C_RESET,
    C_SELECT_CONTROLLER,
    C_SET_CLF,
    C_SET_PID,
    C_SET_VEHICLE,
    C_SET_SENSOR_SCALE,
    C_SET_ESTIMATOR,
    C_SET_FAILSAFE,
) = range(13)

# Nack reasons and parameter ids.
R_INVALID_PARAMETER, R_UNKNOWN_CONTROLLER, R_ESTOP_LATCHED, R_ARMED = range(4)
P_ALPHA, P_BETA, P_DELTA, P_GAMMA, P_LAMBDA = range(5)
P_KP1, P_KI1, P_KD1, P_KP2, P_KI2 = range(5, 10)
P_INERTIA, P_MASS, P_ARM, P_KAPPA1, P_KAPPA2 = range(10, 15)
P_RPM_MIN, P_RPM_MAX, P_PWM_SLOPE, P_PWM_INTERCEPT = range(15, 19)
P_GYRO_DPS, P_ACCEL_G, P_ESTIMATOR_GAIN, P_FAILSAFE_TIMEOUT = range(19, 23)

# Actuators status bits.
S_ARMED, S_FAILSAFE, S_SATURATED, S_ESTOP, S_NONFINITE, S_TRUTH = (1 << i for i in range(6))

MAX_UNSTUFFED = 100  # "more than 100 non-zero bytes before the delimiter" is oversize
LOG_WARN = 1

STOP_PWM = (0, 0, 0, 0)  # "the stop PWM": the README does not give a value; zero duty.
GAP_FIRST_SAMPLE_US = 100_000
G = 9.80665

# Law gains: natural frequency and damping of each axis of the PD, per unit inertia.
OMEGA_N = 20.0  # rad/s
ZETA = 0.8
KP = OMEGA_N * OMEGA_N  # 1/s² per rad
KD = 2.0 * ZETA * OMEGA_N  # 1/s

# Rotor layout: (x, y) of motors 1-4 in units of arm_m, thrust along body +z, and spin (+1:
# its drag torque is +kappa2 rpm² about body z). The README names arm_m, kappa1 and kappa2 but
# gives neither the layout, nor the motor order, nor the sign conventions of the axes. This is
# what the rig showed (realistic actuators, all rotors at hover but one at 120 % thrust, the
# sign of the body rates that followed in State): motor 1 → −y and −z rate, 2 → −x and +z,
# 3 → +y and −z, 4 → +x and +z. A plus layout, numbered 1 on +x, then −y, −x, +y.
MOTORS = (
    (1.0, 0.0, -1.0),
    (0.0, -1.0, 1.0),
    (-1.0, 0.0, -1.0),
    (0.0, 1.0, 1.0),
)


def log(msg):
    sys.stderr.write("v1-board: %s\n" % msg)
    sys.stderr.flush()


# ---------------------------------------------------------------- framing


def _crc_table():
    table = []
    for i in range(256):
        c = i << 8
        for _ in range(8):
            c = ((c << 1) ^ 0x1021) if c & 0x8000 else (c << 1)
        table.append(c & 0xFFFF)
    return table


CRC_TABLE = _crc_table()


def crc16(data):
    """CRC-16/CCITT-FALSE: poly 0x1021, init 0xffff, no reflection, no final XOR."""
    c = 0xFFFF
    for b in data:
        c = ((c << 8) & 0xFFFF) ^ CRC_TABLE[((c >> 8) ^ b) & 0xFF]
    return c


assert crc16(b"123456789") == 0x29B1


def cobs_encode(data):
    out = bytearray([0])
    code_at, code = 0, 1
    for b in data:
        if b == 0:
            out[code_at] = code
            code_at, code = len(out), 1
            out.append(0)
        else:
            out.append(b)
            code += 1
            if code == 0xFF:
                out[code_at] = code
                code_at, code = len(out), 1
                out.append(0)
    out[code_at] = code
    return bytes(out)


def cobs_decode(data):
    """None when `data` (no delimiter, no zero byte) is not valid COBS."""
    out = bytearray()
    i, n = 0, len(data)
    while i < n:
        code = data[i]
        if code == 0 or i + code > n:
            return None
        out += data[i + 1 : i + code]
        i += code
        if code != 0xFF and i < n:
            out.append(0)
    return bytes(out)


def frame(kind, body=b""):
    raw = bytes([(PROTOCOL_VERSION << 5) | kind]) + body
    raw += struct.pack("<H", crc16(raw))
    return cobs_encode(raw) + b"\x00"


def varint(value):
    out = bytearray()
    while True:
        b = value & 0x7F
        value >>= 7
        if value:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


class Malformed(Exception):
    pass


class Reader:
    """Postcard body reader: raises Malformed on a short body or an out-of-range value."""

    def __init__(self, body):
        self.b = body
        self.i = 0

    def take(self, n):
        if self.i + n > len(self.b):
            raise Malformed("short body")
        s = self.b[self.i : self.i + n]
        self.i += n
        return s

    def u8(self):
        return self.take(1)[0]

    def varint(self, bits):
        value, shift = 0, 0
        max_bytes = (bits + 6) // 7
        for _ in range(max_bytes):
            b = self.u8()
            value |= (b & 0x7F) << shift
            if not b & 0x80:
                if value >> bits:
                    raise Malformed("varint overflows u%d" % bits)
                return value
            shift += 7
        raise Malformed("varint too long")

    def f32(self):
        return struct.unpack("<f", self.take(4))[0]

    def f32s(self, n):
        return list(struct.unpack("<%df" % n, self.take(4 * n)))

    def index(self, count):
        """An enum variant index; one this version does not know does not parse."""
        v = self.varint(32)
        if v >= count:
            raise Malformed("unknown variant %d" % v)
        return v

    def end(self):
        if self.i != len(self.b):
            raise Malformed("%d bytes left over" % (len(self.b) - self.i))


class Decoder:
    """Byte stream → frames, with the counters of the README's "What the receiver counts"."""

    def __init__(self):
        self.pending = bytearray()
        self.dropping = False
        self.stats = dict.fromkeys(
            (
                "oversize",
                "cobs_errors",
                "crc_errors",
                "version_mismatch",
                "unknown_kind",
                "malformed",
                "frames_ok",
            ),
            0,
        )

    def push(self, data):
        """Yields (kind, body) for each frame that passes COBS, CRC, version and kind checks;
        the caller parses the body and counts `malformed` or `frames_ok`."""
        start = 0
        n = len(data)
        while start < n:
            z = data.find(b"\x00", start)
            end = n if z < 0 else z
            if not self.dropping:
                self.pending += data[start:end]
                if len(self.pending) > MAX_UNSTUFFED:
                    self.stats["oversize"] += 1
                    self.pending.clear()
                    self.dropping = True
            if z < 0:
                return
            start = z + 1
            if self.dropping:
                self.dropping = False
                continue
            if not self.pending:
                continue  # a lone delimiter is a flush
            run = bytes(self.pending)
            self.pending.clear()
            got = self._check(run)
            if got is not None:
                yield got

    def _check(self, run):
        raw = cobs_decode(run)
        if raw is None or len(raw) < 3:
            self.stats["cobs_errors"] += 1
            return None
        if crc16(raw[:-2]) != struct.unpack("<H", raw[-2:])[0]:
            self.stats["crc_errors"] += 1
            return None
        header = raw[0]
        if header >> 5 != PROTOCOL_VERSION:
            self.stats["version_mismatch"] += 1
            return None
        kind = header & 0x1F
        if kind not in (K_IMU, K_STATE, K_COMMAND):
            self.stats["unknown_kind"] += 1
            return None
        return kind, raw[1:-2]


# ---------------------------------------------------------------- quaternions


def qmul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def qnormalize(q):
    n = math.sqrt(sum(c * c for c in q))
    if not n > 1e-9 or not math.isfinite(n):
        return None
    return tuple(c / n for c in q)


def rotate_inv(q, v):
    """R(q)ᵀ v: a world vector in body axes, for q body → world."""
    w, x, y, z = q
    conj = (w, -x, -y, -z)
    r = qmul(qmul(conj, (0.0, v[0], v[1], v[2])), q)
    return r[1:]


def cross(a, b):
    return (
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    )


def finite(values):
    return all(math.isfinite(v) for v in values)


# ---------------------------------------------------------------- the board


class Board:
    def __init__(self, out_fd):
        self.out_fd = out_fd
        self.decoder = Decoder()
        self.answered = 0
        # Configuration (defaults until the host sets them).
        self.vehicle = None
        self.gyro_dps = 2000
        self.accel_g = 16
        self.truth = False
        self.est_gain = 0.1
        self.failsafe_s = 0.100
        self.controller = CONTROLLER_BOARD
        # Flags and state.
        self.armed = False
        self.estop = False
        self.failsafe = False
        self.nonfinite = False
        self.saturated = False
        self.last_valid = time.monotonic()
        self.pwm = STOP_PWM
        self.torque = (0.0, 0.0, 0.0)
        self.reset_filters()

    def reset_filters(self):
        self.q = (1.0, 0.0, 0.0, 0.0)
        self.est_started = False
        self.prev_t_us = None
        self.gravity_sign = 1.0

    # ---- output

    def send(self, data):
        view = memoryview(data)
        while view:
            try:
                n = os.write(self.out_fd, view)
            except BlockingIOError:
                select.select([], [self.out_fd], [], 0.05)
                continue
            view = view[n:]

    def ack(self, cid):
        self.send(frame(K_ACK, varint(cid)))

    def nack(self, cid, reason, param=None):
        body = varint(cid) + varint(reason)
        if param is not None:
            body += varint(param)
        self.send(frame(K_NACK, body))

    def hello(self):
        body = bytes([PROTOCOL_VERSION, *FIRMWARE_VERSION]) + varint(0)
        body += varint(BOARD_KIND) + bytes([CONTROLLERS_OFFERED])
        self.send(frame(K_HELLO, body))

    def log_frame(self, level, text):
        data = text.encode()[:64]
        self.send(frame(K_LOG, varint(level) + varint(len(data)) + data))

    def status(self):
        s = self.controller << 6
        if self.armed:
            s |= S_ARMED
        if self.failsafe:
            s |= S_FAILSAFE
        if self.saturated and self.armed:
            s |= S_SATURATED
        if self.estop:
            s |= S_ESTOP
        if self.nonfinite:
            s |= S_NONFINITE
        if self.truth:
            s |= S_TRUTH
        return s

    def actuators(self, seq, cycles):
        w, x, y, z = self.q
        if w > 0:  # the implied scalar part is −sqrt(1 − ‖r‖²)
            x, y, z = -x, -y, -z

        def q16(c):
            return max(-32767, min(32767, int(round(c * 32767))))

        body = struct.pack(
            "<H4HB3f3f3hH",
            seq,
            *self.pwm,
            self.status(),
            *self.torque,
            0.0,
            0.0,
            0.0,
            q16(x),
            q16(y),
            q16(z),
            min(cycles, 0xFFFF),
        )
        self.send(frame(K_ACTUATORS, body))
        self.answered += 1

    # ---- arming

    def disarm(self):
        self.armed = False
        self.pwm = STOP_PWM
        self.torque = (0.0, 0.0, 0.0)
        self.saturated = False

    def check_failsafe(self, now):
        if self.armed and now - self.last_valid > self.failsafe_s:
            self.disarm()
            self.failsafe = True
            log("failsafe: no Imu/State for %.0f ms" % (1000 * (now - self.last_valid)))
            self.log_frame(LOG_WARN, "failsafe")

    def failsafe_deadline(self):
        return self.last_valid + self.failsafe_s if self.armed else None

    # ---- frames

    def on_frame(self, kind, body):
        try:
            if kind == K_COMMAND:
                r = Reader(body)
                cid = r.varint(16)
                cmd = r.index(13)
                args = self.parse_command(cmd, r)
                r.end()
            elif kind == K_IMU:
                if len(body) != 18:
                    raise Malformed("Imu body of %d bytes" % len(body))
                seq, t_us, *rest = struct.unpack("<HI3h3h", body)
            else:
                if len(body) != 34:
                    raise Malformed("State body of %d bytes" % len(body))
                seq, t_us, *rest = struct.unpack("<HI4f3f", body)
        except Malformed as e:
            self.decoder.stats["malformed"] += 1
            log("malformed frame of kind 0x%02x dropped: %s" % (kind, e))
            return
        self.decoder.stats["frames_ok"] += 1
        if kind == K_COMMAND:
            self.on_command(cid, cmd, args)
        else:
            self.on_period(kind, seq, t_us, rest)

    def parse_command(self, cmd, r):
        if cmd == C_SELECT_CONTROLLER:
            return r.index(4)
        if cmd == C_SET_CLF:
            a, b, d = r.f32s(3)
            return a, b, d, r.f32s(3), r.f32s(3), r.index(2)
        if cmd == C_SET_PID:
            return [r.f32s(3) for _ in range(5)]
        if cmd == C_SET_VEHICLE:
            return r.f32s(3), r.f32s(8)
        if cmd == C_SET_SENSOR_SCALE:
            return r.varint(16), r.u8()
        if cmd == C_SET_ESTIMATOR:
            return r.index(2), r.f32()
        if cmd == C_SET_FAILSAFE:
            return r.varint(16)
        return None

    def on_command(self, cid, cmd, args):
        if cmd == C_PING:
            self.ack(cid)
            self.hello()
        elif cmd == C_ARM:
            if self.estop:
                self.nack(cid, R_ESTOP_LATCHED)
                return
            if not self.armed:
                self.armed = True
                self.failsafe = False
                self.nonfinite = False
                self.prev_t_us = None  # the next period is a first sample
                self.last_valid = time.monotonic()
                log("armed")
            self.ack(cid)
        elif cmd == C_DISARM:
            if self.armed:
                log("disarmed")
            self.disarm()
            self.ack(cid)
        elif cmd == C_ESTOP:
            self.disarm()
            self.estop = True
            log("emergency stop latched")
            self.ack(cid)
        elif cmd == C_CLEAR_ESTOP:
            self.estop = False
            self.ack(cid)
        elif cmd == C_RESET:
            self.disarm()
            self.failsafe = False
            self.nonfinite = False
            self.reset_filters()
            self.ack(cid)
        elif cmd == C_SELECT_CONTROLLER:
            if not CONTROLLERS_OFFERED & (1 << args):
                self.nack(cid, R_UNKNOWN_CONTROLLER)
                return
            self.controller = args
            self.ack(cid)
        elif cmd == C_SET_CLF:
            a, b, d, gamma, lam, _rho = args
            for p, v in ((P_ALPHA, [a]), (P_BETA, [b]), (P_DELTA, [d])):
                if not finite(v):
                    self.nack(cid, R_INVALID_PARAMETER, p)
                    return
            for p, v in ((P_GAMMA, gamma), (P_LAMBDA, lam)):
                if not finite(v):
                    self.nack(cid, R_INVALID_PARAMETER, p)
                    return
            self.ack(cid)  # not this board's law: checked and kept nowhere
        elif cmd == C_SET_PID:
            for p, v in zip((P_KP1, P_KI1, P_KD1, P_KP2, P_KI2), args):
                if not finite(v) or min(v) < 0:
                    self.nack(cid, R_INVALID_PARAMETER, p)
                    return
            self.ack(cid)
        elif cmd == C_SET_VEHICLE:
            if self.armed:
                self.nack(cid, R_ARMED)
                return
            bad = self.check_vehicle(*args)
            if bad is not None:
                self.nack(cid, R_INVALID_PARAMETER, bad)
                return
            self.set_vehicle(*args)
            self.ack(cid)
        elif cmd == C_SET_SENSOR_SCALE:
            if self.armed:
                self.nack(cid, R_ARMED)
                return
            gyro_dps, accel_g = args
            if gyro_dps == 0:
                self.nack(cid, R_INVALID_PARAMETER, P_GYRO_DPS)
                return
            if accel_g == 0:
                self.nack(cid, R_INVALID_PARAMETER, P_ACCEL_G)
                return
            self.gyro_dps, self.accel_g = gyro_dps, accel_g
            log("sensor scale ±%d °/s, ±%d g" % args)
            self.ack(cid)
        elif cmd == C_SET_ESTIMATOR:
            if self.armed:
                self.nack(cid, R_ARMED)
                return
            mode, gain = args
            if not math.isfinite(gain) or gain < 0:
                self.nack(cid, R_INVALID_PARAMETER, P_ESTIMATOR_GAIN)
                return
            self.truth = mode == 1
            self.est_gain = gain
            log("estimator %s, gain %g rad/s" % ("truth" if self.truth else "Madgwick", gain))
            self.ack(cid)
        elif cmd == C_SET_FAILSAFE:
            if args == 0:
                self.nack(cid, R_INVALID_PARAMETER, P_FAILSAFE_TIMEOUT)
                return
            self.failsafe_s = args / 1000.0
            self.ack(cid)

    @staticmethod
    def check_vehicle(inertia, rest):
        mass, arm, k1, k2, rpm_min, rpm_max, slope, intercept = rest
        if not finite(inertia) or min(inertia) <= 0:
            return P_INERTIA
        for p, v in (
            (P_MASS, mass),
            (P_ARM, arm),
            (P_KAPPA1, k1),
            (P_KAPPA2, k2),
        ):
            if not math.isfinite(v) or v <= 0:
                return p
        if not math.isfinite(rpm_min) or rpm_min < 0:
            return P_RPM_MIN
        if not math.isfinite(rpm_max) or rpm_max <= rpm_min:
            return P_RPM_MAX
        if not math.isfinite(slope) or slope <= 0:
            return P_PWM_SLOPE
        if not math.isfinite(intercept):
            return P_PWM_INTERCEPT
        return None

    def set_vehicle(self, inertia, rest):
        mass, arm, k1, k2, rpm_min, rpm_max, slope, intercept = rest
        self.vehicle = dict(
            inertia=inertia,
            mass=mass,
            arm=arm,
            k1=k1,
            k2=k2,
            rpm_min=rpm_min,
            rpm_max=rpm_max,
            slope=slope,
            intercept=intercept,
        )
        log(
            "vehicle J %s kg·m², %.3g kg, arm %.3g m, kappa1 %.3g, kappa2 %.3g, rpm %g–%g, "
            "pwm %% = %g rpm + %g" % (inertia, mass, arm, k1, k2, rpm_min, rpm_max, slope, intercept)
        )

    # ---- periods

    def on_period(self, kind, seq, t_us, values):
        t0 = time.perf_counter_ns()
        self.last_valid = time.monotonic()
        used = (kind == K_STATE) == self.truth
        if used:
            first = self.prev_t_us is None
            dt_us = 0 if first else (t_us - self.prev_t_us) & 0xFFFFFFFF
            if dt_us == 0 or dt_us > GAP_FIRST_SAMPLE_US:
                first = True
            self.prev_t_us = t_us
            if not self.step(kind, values, 0.0 if first else dt_us * 1e-6):
                self.disarm()
                self.nonfinite = True
                self.reset_filters()
                log("non-finite number in step %d: disarmed" % seq)
        elif not self.armed:
            self.pwm = STOP_PWM
        # else: a frame of the kind the mode does not use, PWM unchanged
        # `cycles`: a Python program has no cycle counter; nanoseconds of the step stand in.
        self.actuators(seq, time.perf_counter_ns() - t0)

    def step(self, kind, values, dt):
        """False when a non-finite number turned up."""
        if kind == K_STATE:
            q = values[0:4]
            omega = values[4:7]
            if not finite(q) or not finite(omega):
                return False
            q = qnormalize(q)
            if q is None:
                return False
            self.q = q
        else:
            gyro_scale = self.gyro_dps / 32768.0 * math.pi / 180.0
            accel_scale = self.accel_g / 32768.0
            omega = tuple(c * gyro_scale for c in values[0:3])
            accel = tuple(c * accel_scale for c in values[3:6])
            self.estimate(omega, accel, dt)
            if not finite(self.q):
                return False
        if not self.armed:
            self.pwm = STOP_PWM
            self.torque = (0.0, 0.0, 0.0)
            return True
        accel = self.law(self.q, omega)
        if not finite(accel):
            return False
        pwm = self.mix(accel)
        if pwm is None:
            return False
        self.pwm = pwm
        return True

    def estimate(self, omega, accel, dt):
        an = math.sqrt(sum(c * c for c in accel))
        if not self.est_started:
            # Tilt from the accelerometer, yaw zero. Which way gravity reads at level (+z or
            # −z) the README does not say: take the sign of z at the first sample, when the
            # vehicle is near level.
            if an > 0.5:
                self.gravity_sign = 1.0 if accel[2] >= 0 else -1.0
                self.q = self.tilt_from_accel(accel, an)
            self.est_started = True
            return
        if dt <= 0:
            return
        w = list(omega)
        if 0.5 < an < 1.5:
            a = tuple(c / an for c in accel)
            v = rotate_inv(self.q, (0.0, 0.0, self.gravity_sign))
            e = cross(a, v)
            k = max(self.est_gain, 0.0) * 2.0
            w = [w[i] + k * e[i] for i in range(3)]
        half = 0.5 * dt
        dq = (1.0, w[0] * half, w[1] * half, w[2] * half)
        q = qnormalize(qmul(self.q, dq))
        if q is None:
            self.q = (math.nan,) * 4
        else:
            self.q = q

    def tilt_from_accel(self, accel, an):
        # Rotation taking body "gravity reading" a to world (0, 0, s): q body → world.
        a = tuple(c / an for c in accel)
        s = self.gravity_sign
        # axis = a × (0,0,s), angle = acos(a·(0,0,s))
        ax = (a[1] * s, -a[0] * s, 0.0)
        dot = a[2] * s
        q = qnormalize((1.0 + dot, ax[0], ax[1], ax[2]))
        return q if q is not None else (1.0, 0.0, 0.0, 0.0)

    @staticmethod
    def law(q, omega):
        """Angular acceleration (rad/s²) towards the identity attitude, at rest."""
        w, x, y, z = q
        sgn = 1.0 if w >= 0 else -1.0
        return tuple(
            -KP * 2.0 * sgn * e - KD * o for e, o in zip((x, y, z), omega)
        )

    def mix(self, accel):
        """PWM of motors 1-4 for hover thrust and the torque J·accel; sets self.torque."""
        v = self.vehicle
        if v is None:
            self.torque = (0.0, 0.0, 0.0)
            return STOP_PWM
        J = v["inertia"]
        tau = [accel[i] * J[i] for i in range(3)]
        self.torque = tuple(tau)
        thrust = v["mass"] * G
        k1, k2, arm = v["k1"], v["k2"], v["arm"]
        # Rotor i: thrust T_i = kappa1 rpm_i² along body +z at arm_m (x_i, y_i), so it adds
        # y_i T_i about x and −x_i T_i about y, and its drag adds spin_i (kappa2/kappa1) T_i
        # about z. A T = (thrust, tau) with the rows of A below mutually orthogonal (a
        # symmetric plus layout), so T = Aᵀ (A Aᵀ)⁻¹ b is a row-by-row projection.
        rows = (
            [1.0, 1.0, 1.0, 1.0],
            [arm * y for (_, y, _) in MOTORS],
            [-arm * x for (x, _, _) in MOTORS],
            [s * k2 / k1 for (_, _, s) in MOTORS],
        )
        b = (thrust, tau[0], tau[1], tau[2])
        T = [0.0] * 4
        for row, bi in zip(rows, b):
            nn = sum(c * c for c in row)
            for i in range(4):
                T[i] += row[i] * bi / nn
        pwm = []
        sat = False
        for Ti in T:
            rpm = math.sqrt(Ti / k1) if Ti > 0 else 0.0
            if rpm < v["rpm_min"]:
                rpm, sat = v["rpm_min"], True
            elif rpm > v["rpm_max"]:
                rpm, sat = v["rpm_max"], True
            pct = v["slope"] * rpm + v["intercept"]
            duty = pct / 100.0 * 65535.0
            if not math.isfinite(duty):
                return None
            pwm.append(max(0, min(65535, int(round(duty)))))
        self.saturated = sat
        return tuple(pwm)


def main():
    in_fd, out_fd = sys.stdin.fileno(), sys.stdout.fileno()
    board = Board(out_fd)
    log("protocol version 1 board (Python), pid %d; offering controller `board`" % os.getpid())
    board.hello()  # at boot; the host may not be listening yet
    reason = "EOF"
    while True:
        deadline = board.failsafe_deadline()
        timeout = None if deadline is None else max(0.0, deadline - time.monotonic()) + 0.001
        ready, _, _ = select.select([in_fd], [], [], timeout)
        if ready:
            try:
                data = os.read(in_fd, 4096)
            except OSError as e:
                if e.errno == errno.EIO:
                    reason = "EIO"
                    break
                raise
            if not data:
                break
            for kind, body in board.decoder.push(data):
                board.on_frame(kind, body)
        board.check_failsafe(time.monotonic())
    board.disarm()
    log(
        "link closed (%s), disarmed; %d periods answered; %s"
        % (
            reason,
            board.answered,
            ", ".join("%s %d" % kv for kv in board.decoder.stats.items()),
        )
    )


if __name__ == "__main__":
    main()
