"""Three independent CiA 402 servo drives (PyPI canopen + python-can), for shaftcal's master.

    python3 tests/python/canopen_drives.py [--bus slcan-pty | --bus socketcan:IFACE]
                                           [--time-scale X] [--shafts-socket PATH] [options]

These are drives that are not the project's own simulated ones (sim/src/canopen/): each is a
`canopen.LocalNode` (its SDO server, `NmtSlave` heartbeat producer, EMCY producer and `PdoMap`
TPDOs) with a CiA 402 power state machine and profile position mode written here from CiA 301 /
CiA 402 as docs/protocols/canopen.md summarises them. shaftcal's master (src/canopen/,
src/gimbal/axis.rs) must be able to identify, configure, enable, move, stop and disable them as it
does its own simulated drives.

Transports (`--bus`):

* `slcan-pty` (default): the script opens a pseudo-terminal and plays a USB SLCAN adapter
  (Lawicel / CANable command set, docs/protocols/slcan.md) on it. Frames from the host go onto a
  python-can `virtual` bus on which the canopen Network with the drives sits; every frame the
  drives send is written back to the host as an SLCAN line while the host has the channel open.
* `socketcan:IFACE`: the Network sits directly on a SocketCAN interface (e.g. a vcan0).

Standard output carries exactly one JSON line, written once the drives are up:

    {"slcan": "/dev/pts/N", "nodes": [1, 2, 3]}      (or {"socketcan": "vcan0", "nodes": [...]})

Everything else (one line per NMT or CiA 402 state change, per move and per TPDO configuration)
goes to standard error. The script ends cleanly (exit status 0) on SIGTERM or SIGINT, and when
standard input closes (unless --ignore-stdin). SIGUSR1 puts every drive into Fault (error code
0x1000, with EMCY), to exercise a master's fault handling.

Node i of --nodes (default 1, 2, 3) is the INS azimuth, star-sensor azimuth and star-sensor
pitch shaft in that order; the per-node options take one value for all nodes or a comma-separated
value per node, with the defaults of bench-configs/default.toml.

With --shafts-socket PATH the drives report their shaft angles to a `shaftcal sim serve --can none
--control-socket PATH` (docs/simulator.md §7): a `set_shafts` line at most every 20 ms while any
drive moves and once after they stop. A socket error is logged and the drives carry on.

Object dictionary and behaviour in brief (values per node; counts are encoder increments):

  1000 device type 0x00020192 (const)      6040 controlword (rw)       6041 statusword (ro)
  1001 error register (ro)                 603F error code (ro)        605A quick stop option (rw)
  1008 device name (const, --device-name)  6060 modes of operation (rw, only 1 accepted)
  1009/100A hardware/software version      6061 modes display (ro)     6062 position demand (ro)
  1017 producer heartbeat ms (rw)          6064 position actual (ro)   606C velocity actual (ro)
  1018:1..4 vendor, product, revision,     6065/6066 following error window / time out (rw)
            serial (--serial-base + node)  6067/6068 position window / time (rw)
  1800..1803 TPDO communication (rw)       607A target (rw)            607D:1/2 sw limits (rw)
  1A00..1A03 TPDO mapping (rw)             6081/6083/6084/6085 profile v, a, d, quick stop d (rw)
                                           6086 motion profile type 0 (const), 6502 modes (ro)

* NMT: boot-up then pre-operational at start; start / stop / pre-operational / reset node /
  reset communication (each reset sends a boot-up again and returns to pre-operational); SDO is
  not answered in Stopped, TPDOs only flow in Operational.
* TPDO1..4 with the CiA 402 predefined mappings (TPDO1 = statusword, valid; 2..4 not valid);
  remapped by SDO in the CiA 301 order; transmission types 0 (on SYNC after a change),
  1..240 (every n-th SYNC), 254/255 (on change of the mapped data, at most once per inhibit
  time, and every event-timer period). Sent once when entering Operational.
* CiA 402: Switch on disabled / Ready to switch on / Switched on / Operation enabled / Quick stop
  active / Fault reaction active / Fault, statusword bit 9 (remote) always set. Disabling
  (shutdown, disable operation, disable voltage) stops the motion where it is. Quick stop
  follows 0x605A (0 stop at once; 1, 5 ramp with 0x6084; 2, 6 ramp with 0x6085; 1, 2 then go to
  Switch on disabled, 5, 6 stay in Quick stop active until enable operation or disable voltage).
* Profile position: the rising edge of controlword bit 4 takes 0x607A (bit 6: relative to the
  previous set-point), checked against 0x607D (outside: refused, acknowledged, no motion,
  statusword bit 11 until the next accepted set-point); bit 5 starts it at once, without bit 5 a
  set-point given during a positioning is buffered (one) and started at target reached (bit 9,
  change on set-point, is treated as bit 5 = 0). Bit 12 acknowledges, and falls when bit 4 is
  cleared and the buffer is empty. Trapezoidal profile with 0x6081/0x6083/0x6084 from the
  present position and velocity; bit 10 once |actual - target| <= 0x6067 for 0x6068 ms
  (0x6067 = 0xFFFFFFFF: when the profile ends); halt (bit 8) ramps down with 0x6084, bit 10 then
  means standing still, and releasing halt resumes the positioning. The actual position follows
  the demand exactly (no following error is modelled).
* Motion (profiles, 0x6068) runs --time-scale times faster than wall time; heartbeats, TPDO
  timers and SDO answers are never scaled.
"""

import argparse
import errno
import json
import logging
import math
import os
import select
import signal
import socket
import string
import sys
import termios
import threading
import time
import tty

import can
import canopen
from canopen import objectdictionary as odm
from canopen.objectdictionary import ODRecord, ODVariable
from canopen.pdo.base import PDO_NOT_VALID
from canopen.sdo import SdoAbortedError

log = logging.getLogger("pydrives")

# ---------------------------------------------------------------------------------------------
# Constants from CiA 301 / CiA 402 (docs/protocols/canopen.md)

DEVICE_TYPE_CIA402_SERVO = 0x00020192

# NMT states as in the heartbeat byte, and NMT command specifiers.
NMT_INITIALISING, NMT_STOPPED, NMT_OPERATIONAL, NMT_PRE_OPERATIONAL = 0x00, 0x04, 0x05, 0x7F
NMT_NAMES = {0x00: "initialising", 0x04: "stopped", 0x05: "operational", 0x7F: "pre-operational"}
NMT_START, NMT_STOP, NMT_ENTER_PRE_OP, NMT_RESET_NODE, NMT_RESET_COMM = 0x01, 0x02, 0x80, 0x81, 0x82

SYNC_COB_ID = 0x080

# SDO abort codes used here.
ABORT_UNSUPPORTED_ACCESS = 0x06010000
ABORT_CANNOT_MAP = 0x06040041
ABORT_MAP_TOO_LONG = 0x06040042
ABORT_INVALID_VALUE = 0x06090030
ABORT_VALUE_TOO_HIGH = 0x06090031
ABORT_VALUE_TOO_LOW = 0x06090032

# Controlword bits (§2.2).
CW_SWITCH_ON = 0x0001
CW_ENABLE_VOLTAGE = 0x0002
CW_QUICK_STOP = 0x0004  # active low
CW_ENABLE_OPERATION = 0x0008
CW_NEW_SET_POINT = 0x0010
CW_CHANGE_IMMEDIATELY = 0x0020
CW_RELATIVE = 0x0040
CW_FAULT_RESET = 0x0080
CW_HALT = 0x0100
CW_CHANGE_ON_SET_POINT = 0x0200

# Statusword bits (§2.3).
SW_VOLTAGE_ENABLED = 0x0010
SW_REMOTE = 0x0200
SW_TARGET_REACHED = 0x0400
SW_INTERNAL_LIMIT = 0x0800
SW_SET_POINT_ACK = 0x1000

# CiA 402 states and the statusword bits 0..6 each shows (§2.3: ready to switch on 0x21,
# switched on 0x23, operation enabled 0x27, all three with bit 5 "no quick stop"; bit 4, voltage
# enabled, wherever the power stage is on).
NOT_READY = "not_ready_to_switch_on"
SWITCH_ON_DISABLED = "switch_on_disabled"
READY_TO_SWITCH_ON = "ready_to_switch_on"
SWITCHED_ON = "switched_on"
OPERATION_ENABLED = "operation_enabled"
QUICK_STOP_ACTIVE = "quick_stop_active"
FAULT_REACTION_ACTIVE = "fault_reaction_active"
FAULT = "fault"
STATE_BITS = {
    NOT_READY: 0x0000,
    SWITCH_ON_DISABLED: 0x0040,
    READY_TO_SWITCH_ON: 0x0021 | SW_VOLTAGE_ENABLED,
    SWITCHED_ON: 0x0023 | SW_VOLTAGE_ENABLED,
    OPERATION_ENABLED: 0x0027 | SW_VOLTAGE_ENABLED,
    QUICK_STOP_ACTIVE: 0x0007 | SW_VOLTAGE_ENABLED,
    FAULT_REACTION_ACTIVE: 0x000F | SW_VOLTAGE_ENABLED,
    FAULT: 0x0008,
}

MODE_PROFILE_POSITION = 1
QUICK_STOP_OPTIONS = (0, 1, 2, 5, 6)  # the ones implemented (CiA 402 default: 2)

# TPDO transmission types that are accepted: synchronous 0..240, event-driven 254/255.
# 241..251 are reserved, 252/253 are RTR-only (remote frames are not answered here).
def _valid_transmission_type(t):
    return t <= 240 or t in (254, 255)


# CiA 402 predefined TPDO mappings (number → entries); TPDO1 is valid at power-on.
PREDEFINED_TPDOS = {
    1: [0x60410010],              # statusword
    2: [0x60410010, 0x60610008],  # statusword, modes of operation display
    3: [0x60410010, 0x60640020],  # statusword, position actual value
    4: [0x60410010, 0x606C0020],  # statusword, velocity actual value
}

I32_MIN, I32_MAX = -(1 << 31), (1 << 31) - 1


# ---------------------------------------------------------------------------------------------
# Configuration of one drive


class NodeConfig:
    """What differs from drive to drive: identity, shaft units, limits, motion defaults."""

    def __init__(self, node_id, shaft, *, device_name, vendor_id, product_code, revision, serial,
                 counts_per_rev, gear_ratio, direction, zero_offset_counts, limits_deg,
                 velocity_deg_s, accel_deg_s2, heartbeat_ms):
        self.node_id = node_id
        self.shaft = shaft  # "ins_azimuth", "star_azimuth", "star_pitch" (or None)
        self.device_name = device_name
        self.vendor_id = vendor_id
        self.product_code = product_code
        self.revision = revision
        self.serial = serial
        self.counts_per_rev = counts_per_rev
        self.gear_ratio = gear_ratio
        self.direction = direction
        self.zero_offset_counts = zero_offset_counts
        self.limits_deg = limits_deg  # (min, max) or None
        self.velocity_deg_s = velocity_deg_s
        self.accel_deg_s2 = accel_deg_s2
        self.heartbeat_ms = heartbeat_ms

    @property
    def counts_per_degree(self):
        return self.counts_per_rev * self.gear_ratio / 360.0

    def counts(self, deg):
        """Shaft degrees → counts, clamped into INTEGER32."""
        c = round(self.direction * deg * self.counts_per_degree) + self.zero_offset_counts
        return max(I32_MIN, min(I32_MAX, c))

    def degrees(self, counts):
        """Counts → shaft degrees (docs/simulator.md §3)."""
        return self.direction * (counts - self.zero_offset_counts) / self.counts_per_degree

    def limit_counts(self):
        """0x607D:1/2 defaults; (0, 0) = no software limits."""
        if self.limits_deg is None:
            return 0, 0
        a, b = (self.counts(d) for d in self.limits_deg)
        return min(a, b), max(a, b)


def build_object_dictionary(cfg):
    """The object dictionary of one drive: every object the master reads or writes, with the
    CiA data type and access, defaults from `cfg`."""
    od = canopen.ObjectDictionary()
    od.node_id = cfg.node_id

    def var(index, sub, name, data_type, access, default, mappable=False):
        v = ODVariable(name, index, sub)
        v.data_type = data_type
        v.access_type = access
        v.default = default
        v.pdo_mappable = mappable
        return v

    def record(index, name, members):
        r = ODRecord(name, index)
        for m in members:
            r.add_member(m)
        od.add_object(r)

    U8, U16, U32 = odm.UNSIGNED8, odm.UNSIGNED16, odm.UNSIGNED32
    I8, I16, I32 = odm.INTEGER8, odm.INTEGER16, odm.INTEGER32
    STR = odm.VISIBLE_STRING
    cpd = cfg.counts_per_degree
    accel = round(cfg.accel_deg_s2 * cpd)

    # Communication profile area (CiA 301).
    od.add_object(var(0x1000, 0, "Device type", U32, "const", DEVICE_TYPE_CIA402_SERVO))
    od.add_object(var(0x1001, 0, "Error register", U8, "ro", 0, mappable=True))
    od.add_object(var(0x1008, 0, "Manufacturer device name", STR, "const", cfg.device_name))
    od.add_object(var(0x1009, 0, "Manufacturer hardware version", STR, "const", "1.0"))
    od.add_object(var(0x100A, 0, "Manufacturer software version", STR, "const",
                      f"canopen_drives.py (canopen {canopen.__version__})"))
    od.add_object(var(0x1017, 0, "Producer heartbeat time", U16, "rw", cfg.heartbeat_ms))
    record(0x1018, "Identity object", [
        var(0x1018, 0, "Number of entries", U8, "const", 4),
        var(0x1018, 1, "Vendor-ID", U32, "ro", cfg.vendor_id),
        var(0x1018, 2, "Product code", U32, "ro", cfg.product_code),
        var(0x1018, 3, "Revision number", U32, "ro", cfg.revision),
        var(0x1018, 4, "Serial number", U32, "ro", cfg.serial),
    ])
    for n, entries in PREDEFINED_TPDOS.items():
        cob_id = (0x180 + 0x100 * (n - 1) + cfg.node_id) | (0 if n == 1 else PDO_NOT_VALID)
        record(0x1800 + n - 1, f"TPDO{n} communication parameter", [
            var(0x1800 + n - 1, 0, "Highest sub-index supported", U8, "const", 5),
            var(0x1800 + n - 1, 1, "COB-ID used by TPDO", U32, "rw", cob_id),
            var(0x1800 + n - 1, 2, "Transmission type", U8, "rw", 255),
            var(0x1800 + n - 1, 3, "Inhibit time", U16, "rw", 0),
            var(0x1800 + n - 1, 5, "Event timer", U16, "rw", 0),
        ])
        record(0x1A00 + n - 1, f"TPDO{n} mapping parameter", [
            var(0x1A00 + n - 1, 0, "Number of mapped objects", U8, "rw", len(entries)),
            *(var(0x1A00 + n - 1, i, f"Mapped object {i}", U32, "rw",
                  entries[i - 1] if i <= len(entries) else 0) for i in range(1, 9)),
        ])

    # Device profile area (CiA 402).
    od.add_object(var(0x603F, 0, "Error code", U16, "ro", 0, mappable=True))
    od.add_object(var(0x6040, 0, "Controlword", U16, "rw", 0, mappable=True))
    od.add_object(var(0x6041, 0, "Statusword", U16, "ro", 0, mappable=True))
    od.add_object(var(0x605A, 0, "Quick stop option code", I16, "rw", 2))
    od.add_object(var(0x6060, 0, "Modes of operation", I8, "rw", 0, mappable=True))
    od.add_object(var(0x6061, 0, "Modes of operation display", I8, "ro", 0, mappable=True))
    od.add_object(var(0x6062, 0, "Position demand value", I32, "ro", 0, mappable=True))
    od.add_object(var(0x6064, 0, "Position actual value", I32, "ro", 0, mappable=True))
    od.add_object(var(0x6065, 0, "Following error window", U32, "rw", round(cpd)))
    od.add_object(var(0x6066, 0, "Following error time out", U16, "rw", 100))
    od.add_object(var(0x6067, 0, "Position window", U32, "rw", 10))
    od.add_object(var(0x6068, 0, "Position window time", U16, "rw", 5))
    od.add_object(var(0x606C, 0, "Velocity actual value", I32, "ro", 0, mappable=True))
    od.add_object(var(0x607A, 0, "Target position", I32, "rw", 0, mappable=True))
    lo, hi = cfg.limit_counts()
    record(0x607D, "Software position limit", [
        var(0x607D, 0, "Highest sub-index supported", U8, "const", 2),
        var(0x607D, 1, "Min position limit", I32, "rw", lo),
        var(0x607D, 2, "Max position limit", I32, "rw", hi),
    ])
    od.add_object(var(0x6081, 0, "Profile velocity", U32, "rw", round(cfg.velocity_deg_s * cpd)))
    od.add_object(var(0x6083, 0, "Profile acceleration", U32, "rw", accel))
    od.add_object(var(0x6084, 0, "Profile deceleration", U32, "rw", accel))
    od.add_object(var(0x6085, 0, "Quick stop deceleration", U32, "rw", 4 * accel))
    od.add_object(var(0x6086, 0, "Motion profile type", I16, "const", 0))  # linear ramp
    od.add_object(var(0x6502, 0, "Supported drive modes", U32, "ro",
                      1 << (MODE_PROFILE_POSITION - 1)))
    return od


# ---------------------------------------------------------------------------------------------
# Trapezoidal motion profile


class Profile:
    """A piecewise constant-acceleration motion in motion time: segments of (start time,
    start position, start velocity, acceleration, duration). Ends at rest at `end_pos`."""

    def __init__(self, segments, end_pos):
        self.segments = segments
        self.end_pos = end_pos
        self.end_time = segments[-1][0] + segments[-1][4] if segments else 0.0

    def sample(self, t):
        """(position, velocity, finished) at motion time t."""
        if not self.segments or t >= self.end_time:
            return self.end_pos, 0.0, True
        for t0, p0, v0, a, dur in self.segments:
            if t < t0 + dur:
                tau = max(0.0, t - t0)
                return p0 + v0 * tau + 0.5 * a * tau * tau, v0 + a * tau, False
        return self.end_pos, 0.0, True

    @staticmethod
    def brake(t, p, v, dec):
        """Ramp down from velocity v to rest with deceleration dec."""
        if v == 0.0:
            return None
        dur = abs(v) / dec
        return Profile([(t, p, v, -math.copysign(dec, v), dur)], p + v * dur / 2.0)

    @staticmethod
    def move(t, p, v, target, vmax, acc, dec):
        """From position p and velocity v at time t to rest at `target`: brake first if moving
        away from the target or too fast to stop before it, then accelerate (or slow down) to
        the peak velocity, cruise, and decelerate onto the target."""
        segs = []
        s = target - p
        if v != 0.0 and (v * s < 0 or v * v / (2 * dec) > abs(s)):
            dur = abs(v) / dec
            segs.append((t, p, v, -math.copysign(dec, v), dur))
            p, t, v = p + v * dur / 2.0, t + dur, 0.0
            s = target - p
        if abs(s) < 1e-9 and v == 0.0:
            return Profile(segs, float(target)) if segs else None
        d = 1.0 if s > 0 else -1.0
        dist, u = abs(s), abs(v)  # v is now zero or points at the target
        if u > vmax:  # slow down to the profile velocity first
            vp, a1 = vmax, -dec
        else:  # peak velocity: full vmax if there is room for a cruise, else the triangle's
            vp = min(vmax, math.sqrt((2 * dist + u * u / acc) / (1 / acc + 1 / dec)))
            vp, a1 = max(vp, u), acc
        d1 = abs(vp * vp - u * u) / (2 * abs(a1))
        t1 = abs(vp - u) / abs(a1)
        d3 = vp * vp / (2 * dec)
        t3 = vp / dec
        d2 = max(0.0, dist - d1 - d3)
        t2 = d2 / vp if vp > 0 else 0.0
        pos = p
        for a, dur, v0 in ((d * math.copysign(abs(a1), vp - u), t1, d * u),
                           (0.0, t2, d * vp),
                           (-d * dec, t3, d * vp)):
            if dur > 0:
                segs.append((t, pos, v0, a, dur))
                pos += v0 * dur + 0.5 * a * dur * dur
                t += dur
        return Profile(segs, float(target))


# ---------------------------------------------------------------------------------------------
# One drive


class Drive:
    """One CiA 402 drive on a canopen LocalNode. Every entry point (SDO request, NMT command,
    SYNC, the periodic tick) runs under `self.lock`, so the SDO server, the state machine and
    the TPDOs see one consistent drive."""

    def __init__(self, network, cfg, clock):
        self.cfg = cfg
        self.id = cfg.node_id
        self.clock = clock  # motion time, seconds
        self.od = build_object_dictionary(cfg)
        self.node = canopen.LocalNode(self.id, self.od)
        network.add_node(self.node)
        self.network = network
        self.lock = threading.RLock()
        # With a shaft reporter (--shafts-socket), "target reached" waits until the reporter has
        # sent the position the drive stands at, so that nothing reads the shaft before the
        # simulated theodolites know where it is.
        self.awaits_report = False
        self.reported_deg = None
        self.name = f"node {self.id}" + (f" ({cfg.shaft})" if cfg.shaft else "")

        self._reset_application_state()
        self.tpdos = {}  # number → runtime state of the TPDO (see _rebuild_tpdos)
        self.tpdo_dirty = True
        self.force_tpdo = False
        self.fault_request = None

        # canopen's LocalNode: read callbacks give the live CiA 402 objects; the write callback
        # checks values and acts on them (NmtSlave's own write callback restarts the heartbeat
        # on 0x1017).
        self.node.add_read_callback(self._on_read)
        self.node.add_write_callback(self._on_write)
        # The SDO server answers under the drive's lock and not at all in NMT Stopped.
        sdo = self.node.sdo
        network.unsubscribe(sdo.rx_cobid, sdo.on_request)
        network.subscribe(sdo.rx_cobid, self._on_sdo_request)
        # NMT: NmtSlave alone would keep a reset node in "initialising" and send 0x00 as its
        # heartbeat; this handler resets the objects, sends the boot-up and enters
        # pre-operational, as CiA 301 requires.
        network.unsubscribe(0, self.node.nmt.on_command)
        network.subscribe(0, self._on_nmt)
        network.subscribe(SYNC_COB_ID, self._on_sync)

    # -- values -----------------------------------------------------------------------------

    def get(self, index, sub=0):
        """The decoded value of an object, as an SDO upload would see it."""
        obj = self.od.get_variable(index, sub)
        return obj.decode_raw(self.node.get_data(index, sub))

    def nmt_state(self):
        return self.node.nmt._state

    def mode(self):
        return self.get(0x6060)

    def shaft_deg(self):
        with self.lock:
            self.update()
            return self.cfg.degrees(round(self.pos))

    def moving(self):
        with self.lock:
            self.update()
            return self.profile is not None

    # -- CiA 402 state -----------------------------------------------------------------------

    def _reset_application_state(self):
        """Power-on state of the drive application (also after NMT reset node). The position
        is kept, as by an absolute encoder."""
        pos = getattr(self, "pos", float(self.cfg.zero_offset_counts))
        self.state = SWITCH_ON_DISABLED  # transitions 0 and 1 (automatic, immediate)
        self.cw = 0
        self.pos, self.vel = pos, 0.0
        self.profile = None
        self.target = round(pos)  # the active set-point
        self.last_setpoint = self.target  # base of relative set-points
        self.buffered = None  # a set-point waiting for the present positioning to end
        self.ack = False  # statusword bit 12
        self.internal_limit = False  # statusword bit 11
        self.halted = False
        self.window_since = float("-inf")  # motion time since the actual is in the window
        self.reached_logged = True
        self.quick_stop_option = None
        self.error_code = 0
        self.error_register = 0

    def _set_state(self, new, why):
        if new != self.state:
            log.info("%s: %s -> %s (%s)", self.name, self.state, new, why)
            self.state = new

    def _stop_motion(self):
        """Leave the positioning where it is: no profile, the target is the present position."""
        if self.profile is not None:
            log.info("%s: motion stopped at %d counts (%.4f deg)", self.name, round(self.pos),
                     self.cfg.degrees(round(self.pos)))
        self.profile = None
        self.vel = 0.0
        self.target = self.last_setpoint = round(self.pos)
        self.buffered = None
        self.ack = False
        self.halted = False
        self.window_since = float("-inf")
        self.reached_logged = True

    def _in_profile_position(self):
        return self.state == OPERATION_ENABLED and self.mode() == MODE_PROFILE_POSITION

    def _target_reached(self, t):
        if not self._in_profile_position() or self.halted:
            return self.profile is None  # standing still
        window = self.get(0x6067)
        if window == 0xFFFFFFFF:  # window control off
            return self.profile is None
        return (self.window_since is not None
                and (t - self.window_since) * 1000.0 >= self.get(0x6068))

    def statusword(self):
        t = self.clock()
        sw = STATE_BITS[self.state] | SW_REMOTE
        if self._target_reached(t) and (
                not self.awaits_report
                or self.reported_deg == self.cfg.degrees(round(self.pos))):
            sw |= SW_TARGET_REACHED
        if self.internal_limit:
            sw |= SW_INTERNAL_LIMIT
        if self._in_profile_position() and self.ack:
            sw |= SW_SET_POINT_ACK
        return sw

    def update(self):
        """Advance the drive to the present motion time: the profile, the automatic
        transitions, the position window and the set-point buffer."""
        t = self.clock()
        if self.profile is not None:
            self.pos, self.vel, done = self.profile.sample(t)
            if done:
                self.profile = None
        if self.state == QUICK_STOP_ACTIVE and self.profile is None \
                and self.quick_stop_option in (1, 2):
            self._set_state(SWITCH_ON_DISABLED, "quick stop completed")
            self._stop_motion()
        elif self.state == FAULT_REACTION_ACTIVE and self.profile is None:
            self._set_state(FAULT, "fault reaction completed")
            self._stop_motion()
        if not self._in_profile_position():
            return
        window = self.get(0x6067)
        if abs(self.pos - self.target) <= window:
            if self.window_since is None:
                self.window_since = t
        else:
            self.window_since = None
        reached = self._target_reached(t)
        if reached and not self.halted and not self.reached_logged:
            self.reached_logged = True
            log.info("%s: target reached, %d counts (%.4f deg)", self.name, round(self.pos),
                     self.cfg.degrees(round(self.pos)))
        if reached and not self.halted and self.buffered is not None:
            target, self.buffered = self.buffered, None
            self._start_set_point(target, t, "buffered")
        if not (self.cw & CW_NEW_SET_POINT) and self.buffered is None:
            self.ack = False

    def on_controlword(self, new):
        """Controlword 0x6040 written: the state machine (§2.4), then profile position."""
        self.update()
        t = self.clock()
        old, self.cw = self.cw, new
        why = f"controlword 0x{new:04X}"
        if new & CW_FAULT_RESET and not old & CW_FAULT_RESET and self.state == FAULT:
            self._set_state(SWITCH_ON_DISABLED, why + ", fault reset")  # transition 15
            self.error_code = self.error_register = 0
            self.internal_limit = False
            self._emcy(0)
            return
        if self.state in (FAULT, FAULT_REACTION_ACTIVE, NOT_READY):
            return  # the controlword is ignored until the fault is reset
        if not new & CW_ENABLE_VOLTAGE:  # disable voltage: 7, 9, 10, 12
            if self.state != SWITCH_ON_DISABLED:
                self._set_state(SWITCH_ON_DISABLED, why + ", disable voltage")
                self._stop_motion()
        elif not new & CW_QUICK_STOP:  # quick stop: 7, 10, 11
            if self.state == OPERATION_ENABLED:
                self._quick_stop(t, why)
            elif self.state in (READY_TO_SWITCH_ON, SWITCHED_ON):
                self._set_state(SWITCH_ON_DISABLED, why + ", quick stop")
        elif not new & CW_SWITCH_ON:  # shutdown (bits 2, 1 set, bit 0 clear): 2, 6, 8
            if self.state in (SWITCH_ON_DISABLED, SWITCHED_ON, OPERATION_ENABLED):
                self._set_state(READY_TO_SWITCH_ON, why + ", shutdown")
                self._stop_motion()
        elif not new & CW_ENABLE_OPERATION:  # switch on: 3; disable operation: 5
            if self.state in (READY_TO_SWITCH_ON, OPERATION_ENABLED):
                self._set_state(SWITCHED_ON, why + ", switch on")
                self._stop_motion()
        else:  # enable operation (bits 3..0 set): 4, 3 + 4, 16
            if self.state in (SWITCHED_ON, READY_TO_SWITCH_ON) or (
                    self.state == QUICK_STOP_ACTIVE and self.quick_stop_option in (5, 6)
                    and self.profile is None):
                self._set_state(OPERATION_ENABLED, why + ", enable operation")
                self._stop_motion()  # the demand starts at the actual position
        if self._in_profile_position():
            self._profile_position_controlword(old, new, t)

    def _profile_position_controlword(self, old, new, t):
        halt = bool(new & CW_HALT)
        if halt and not self.halted:
            self.halted = True
            if self.profile is not None:
                log.info("%s: halt", self.name)
                self.profile = Profile.brake(t, self.pos, self.vel, self.get(0x6084))
        elif not halt and self.halted:
            self.halted = False
            log.info("%s: halt released", self.name)
            self._plan(self.target, t)
        if new & CW_NEW_SET_POINT and not old & CW_NEW_SET_POINT:
            self._new_set_point(new, t)
        if not new & CW_NEW_SET_POINT and self.buffered is None:
            self.ack = False

    def _new_set_point(self, cw, t):
        raw = self.get(0x607A)
        relative = bool(cw & CW_RELATIVE)
        target = self.last_setpoint + raw if relative else raw
        lo, hi = self.get(0x607D, 1), self.get(0x607D, 2)
        if not I32_MIN <= target <= I32_MAX or ((lo, hi) != (0, 0) and not lo <= target <= hi):
            # Refused: acknowledged (so the master sees the answer), nothing moves, bit 11.
            self.internal_limit = True
            self.ack = True
            log.warning("%s: set-point %d counts (%.4f deg) outside the software limits "
                        "0x607D %d..%d: refused, internal limit active", self.name, target,
                        self.cfg.degrees(target), lo, hi)
            return
        if cw & CW_CHANGE_IMMEDIATELY or self._target_reached(t):
            self._start_set_point(target, t, "relative" if relative else "absolute")
        elif self.buffered is None:
            self.buffered = self.last_setpoint = target
            self.ack = True
            self.internal_limit = False
            log.info("%s: set-point %d counts buffered until target reached", self.name, target)
        else:
            log.warning("%s: set-point buffer full: %d counts ignored", self.name, target)

    def _start_set_point(self, target, t, kind):
        self.target = self.last_setpoint = target
        self.internal_limit = False
        self.ack = True
        self.window_since = None
        self.reached_logged = False
        log.info("%s: move (%s) %d -> %d counts (%.4f -> %.4f deg), v %d a %d d %d%s", self.name,
                 kind, round(self.pos), target, self.cfg.degrees(round(self.pos)),
                 self.cfg.degrees(target), self.get(0x6081), self.get(0x6083), self.get(0x6084),
                 ", halted" if self.halted else "")
        if not self.halted:
            self._plan(target, t)

    def _plan(self, target, t):
        self.profile = Profile.move(t, self.pos, self.vel, target, float(self.get(0x6081)),
                                    float(self.get(0x6083)), float(self.get(0x6084)))

    def _quick_stop(self, t, why):
        option = self.get(0x605A)
        self.quick_stop_option = option
        if option == 0:  # disable drive function at once
            self._set_state(SWITCH_ON_DISABLED, why + ", quick stop (0x605A = 0)")
            self._stop_motion()
            return
        self._set_state(QUICK_STOP_ACTIVE, why + f", quick stop (0x605A = {option})")
        dec = self.get(0x6084) if option in (1, 5) else self.get(0x6085)
        self.buffered = None
        self.ack = False
        self.halted = False
        self.profile = Profile.brake(t, self.pos, self.vel, float(dec))

    def fault(self, code):
        """Enter Fault reaction active (quick stop ramp), then Fault; EMCY with `code`."""
        with self.lock:
            self.update()
            if self.state in (FAULT, FAULT_REACTION_ACTIVE):
                return
            self._set_state(FAULT_REACTION_ACTIVE, f"fault 0x{code:04X}")
            self.error_code, self.error_register = code, 0x01
            self.buffered, self.ack, self.halted = None, False, False
            self.profile = Profile.brake(self.clock(), self.pos, self.vel,
                                         float(self.get(0x6085)))
            self._emcy(code)
            self.update()

    def _emcy(self, code):
        if self.nmt_state() in (NMT_PRE_OPERATIONAL, NMT_OPERATIONAL):
            self.node.emcy.send(code, self.error_register)

    # -- object dictionary callbacks -------------------------------------------------------

    def _on_read(self, index, subindex, od, **_):
        """Values of the objects the drive itself updates."""
        if index not in (0x1001, 0x603F, 0x6041, 0x6061, 0x6062, 0x6064, 0x606C):
            return None
        with self.lock:
            self.update()
            if index == 0x6041:
                return self.statusword()
            if index == 0x6061:
                return self.mode()
            if index in (0x6062, 0x6064):
                return max(I32_MIN, min(I32_MAX, round(self.pos)))
            if index == 0x606C:
                return max(I32_MIN, min(I32_MAX, round(self.vel)))
            if index == 0x603F:
                return self.error_code
            return self.error_register

    def _on_write(self, index, subindex, od, data, **_):
        """Check a write before canopen stores it (raise SdoAbortedError to refuse), then act."""
        value = od.decode_raw(data)
        if index == 0x6040:
            self.on_controlword(value)
        elif index == 0x6060 and value != MODE_PROFILE_POSITION:
            raise SdoAbortedError(ABORT_INVALID_VALUE)  # only profile position
        elif index == 0x605A and value not in QUICK_STOP_OPTIONS:
            raise SdoAbortedError(ABORT_INVALID_VALUE)
        elif index in (0x6081, 0x6083, 0x6084, 0x6085) and value == 0:
            raise SdoAbortedError(ABORT_VALUE_TOO_LOW)
        elif index == 0x1017:
            log.info("%s: heartbeat producer time %d ms", self.name, value)
        elif 0x1800 <= index <= 0x1803:
            self._check_tpdo_communication(index - 0x1800 + 1, subindex, value)
            self.tpdo_dirty = True
        elif 0x1A00 <= index <= 0x1A03:
            self._check_tpdo_mapping(index - 0x1A00 + 1, subindex, value)
            self.tpdo_dirty = True

    def _check_tpdo_communication(self, n, sub, value):
        cob_id = self.get(0x1800 + n - 1, 1)
        valid = not cob_id & PDO_NOT_VALID
        if sub == 1:
            if value & (1 << 29) or (not value & PDO_NOT_VALID and (value & 0x7FF) == 0):
                raise SdoAbortedError(ABORT_INVALID_VALUE)  # 11-bit identifiers only, not 0
            # CiA 301: a valid PDO's identifier cannot change; invalidate it first.
            if valid and not value & PDO_NOT_VALID and (value & 0x7FF) != (cob_id & 0x7FF):
                raise SdoAbortedError(ABORT_INVALID_VALUE)
        elif sub == 2 and not _valid_transmission_type(value):
            raise SdoAbortedError(ABORT_INVALID_VALUE)
        elif sub == 3 and valid:
            raise SdoAbortedError(ABORT_INVALID_VALUE)  # inhibit time only while not valid

    def _check_tpdo_mapping(self, n, sub, value):
        """CiA 301 mapping procedure: only while the PDO is not valid, entries only while the
        count is 0, the count only over mappable entries of at most 64 bits in all."""
        if not self.get(0x1800 + n - 1, 1) & PDO_NOT_VALID:
            raise SdoAbortedError(ABORT_UNSUPPORTED_ACCESS)
        mapping = 0x1A00 + n - 1
        if sub == 0:
            if value > 8:
                raise SdoAbortedError(ABORT_VALUE_TOO_HIGH)
            bits = 0
            for i in range(1, value + 1):
                entry = self.get(mapping, i)
                if self._mapped_object(entry) is None:
                    raise SdoAbortedError(ABORT_CANNOT_MAP)
                bits += entry & 0xFF
            if bits > 64:
                raise SdoAbortedError(ABORT_MAP_TOO_LONG)
        else:
            if self.get(mapping, 0) != 0:
                raise SdoAbortedError(ABORT_UNSUPPORTED_ACCESS)
            if value != 0 and self._mapped_object(value) is None:
                raise SdoAbortedError(ABORT_CANNOT_MAP)

    def _mapped_object(self, entry):
        """The object a mapping entry names, if it exists, is mappable and has that length."""
        obj = self.od.get_variable(entry >> 16, (entry >> 8) & 0xFF)
        if obj is None or not obj.pdo_mappable or len(obj) != (entry & 0xFF):
            return None
        return obj

    # -- CAN entry points -------------------------------------------------------------------

    def _on_sdo_request(self, can_id, data, timestamp):
        if len(data) != 8:
            return  # CiA 301: SDO frames have 8 bytes; others are not answered
        with self.lock:
            if self.nmt_state() in (NMT_INITIALISING, NMT_STOPPED):
                return
            self.node.sdo.on_request(can_id, data, timestamp)

    def _on_nmt(self, can_id, data, timestamp):
        if len(data) != 2 or data[1] not in (0, self.id):
            return
        cs = data[0]
        with self.lock:
            old = self.nmt_state()
            nmt = self.node.nmt
            if cs == NMT_START and old != NMT_INITIALISING:
                nmt.send_command(NMT_START)
                self.force_tpdo = old != NMT_OPERATIONAL
            elif cs == NMT_STOP:
                nmt.send_command(NMT_STOP)
            elif cs == NMT_ENTER_PRE_OP:
                nmt.send_command(NMT_ENTER_PRE_OP)
            elif cs in (NMT_RESET_NODE, NMT_RESET_COMM):
                self._reset(application=cs == NMT_RESET_NODE)
                return
            else:
                return
            if self.nmt_state() != old:
                log.info("%s: NMT %s -> %s", self.name, NMT_NAMES.get(old, old),
                         NMT_NAMES.get(self.nmt_state(), self.nmt_state()))

    def _reset(self, application):
        """NMT reset node (the application and the communication objects back to their
        defaults) or reset communication (0x1000..0x1FFF only), then boot-up and
        pre-operational."""
        nmt = self.node.nmt
        nmt.stop_heartbeat()
        store = self.node.data_store
        if application:
            store.clear()
            self.update()
            self._reset_application_state()
        else:
            for index in [i for i in store if 0x1000 <= i <= 0x1FFF]:
                del store[index]
        self.tpdo_dirty = True
        self._rebuild_tpdos()
        log.info("%s: NMT reset %s", self.name, "node" if application else "communication")
        self.power_on()

    def power_on(self):
        """Boot-up message, then pre-operational with the heartbeat of 0x1017 (canopen's
        NmtSlave: the transition initialising → pre-operational starts the heartbeat)."""
        with self.lock:
            nmt = self.node.nmt
            nmt.send_command(NMT_RESET_NODE)    # state initialising + boot-up 0x700+n: 00
            nmt.send_command(NMT_ENTER_PRE_OP)  # pre-operational, heartbeat starts
            log.info("%s: boot-up, pre-operational, heartbeat %d ms", self.name, self.get(0x1017))

    def _on_sync(self, can_id, data, timestamp):
        with self.lock:
            if self.nmt_state() != NMT_OPERATIONAL:
                return
            self.update()
            for rt in self.tpdos.values():
                if not rt["map"].enabled or rt["type"] > 240:
                    continue
                rt["syncs"] += 1
                payload = self._tpdo_payload(rt)
                if rt["type"] == 0:
                    if payload != rt["last"]:
                        self._send_tpdo(rt, payload, time.monotonic())
                elif rt["syncs"] % rt["type"] == 0:
                    self._send_tpdo(rt, payload, time.monotonic())

    # -- TPDOs -------------------------------------------------------------------------------

    def _rebuild_tpdos(self):
        """Read the TPDO objects into canopen's PdoMap objects (the mapping, the COB-ID) and the
        scheduling state: done after any SDO write to 0x1800..0x1803 / 0x1A00..0x1A03."""
        self.tpdo_dirty = False
        for n, pdo_map in self.node.tpdo.map.items():
            if n > 4:
                continue
            comm, mapping = 0x1800 + n - 1, 0x1A00 + n - 1
            cob_id = self.get(comm, 1)
            pdo_map.cob_id = cob_id & 0x7FF
            pdo_map.enabled = not cob_id & PDO_NOT_VALID
            pdo_map.trans_type = self.get(comm, 2)
            pdo_map.inhibit_time = self.get(comm, 3)
            pdo_map.event_timer = self.get(comm, 5)
            pdo_map.clear()
            for i in range(1, self.get(mapping, 0) + 1):
                entry = self.get(mapping, i)
                pdo_map.add_variable(entry >> 16, (entry >> 8) & 0xFF, entry & 0xFF)
            old = self.tpdos.get(n)
            config = (pdo_map.cob_id, pdo_map.enabled, pdo_map.trans_type,
                      pdo_map.inhibit_time, pdo_map.event_timer,
                      tuple((v.index, v.subindex, v.length) for v in pdo_map.map))
            if old is not None and old["config"] == config:
                continue
            self.tpdos[n] = {"map": pdo_map, "config": config, "type": pdo_map.trans_type,
                             "last": None, "sent_at": float("-inf"), "syncs": 0}
            if pdo_map.enabled:
                log.info("%s: TPDO%d on 0x%03X, type %d, event timer %d ms, inhibit %d x 100 us:"
                         " %s", self.name, n, pdo_map.cob_id, pdo_map.trans_type,
                         pdo_map.event_timer, pdo_map.inhibit_time,
                         " ".join(f"{v.index:04X}:{v.subindex:02X}/{v.length}"
                                  for v in pdo_map.map) or "(empty)")

    def _tpdo_payload(self, rt):
        pdo_map = rt["map"]
        for v in pdo_map.map:
            v.raw = self.get(v.index, v.subindex)
        return bytes(pdo_map.data)

    def _send_tpdo(self, rt, payload, now):
        rt["map"].transmit()
        rt["last"], rt["sent_at"] = payload, now

    def tick(self):
        """Periodic work (wall time): motion, a requested fault, event-driven TPDOs."""
        with self.lock:
            self.update()
            if self.fault_request is not None:
                code, self.fault_request = self.fault_request, None
                self.fault(code)
            if self.tpdo_dirty:
                self._rebuild_tpdos()
            if self.nmt_state() != NMT_OPERATIONAL:
                self.force_tpdo = False
                return
            now = time.monotonic()
            force, self.force_tpdo = self.force_tpdo, False
            for rt in self.tpdos.values():
                pdo_map = rt["map"]
                if not pdo_map.enabled or rt["type"] < 254 or not pdo_map.map:
                    continue
                payload = self._tpdo_payload(rt)
                since = now - rt["sent_at"]
                timer_due = pdo_map.event_timer and since * 1000.0 >= pdo_map.event_timer
                inhibit_over = since * 10000.0 >= pdo_map.inhibit_time
                if (force or payload != rt["last"] or timer_due) and inhibit_over:
                    self._send_tpdo(rt, payload, now)


# ---------------------------------------------------------------------------------------------
# The emulated SLCAN adapter on a pseudo-terminal


class SlcanAdapter:
    """A USB SLCAN adapter (docs/protocols/slcan.md §2–§5) on the master side of a PTY: host
    lines become frames on `bus`, frames on `bus` become lines to the host while the channel
    is open. The adapter outlives host sessions: when the host closes the port (EIO on the
    master side) the channel closes and the adapter waits for the next host."""

    MAX_LINE = 64
    HEX = set(string.hexdigits)

    def __init__(self, bus, acks, stop, verbose):
        self.bus = bus
        self.acks = acks  # "cr" (CANable), "lawicel" (z/Z after frames) or "none"
        self.stop = stop
        self.verbose = verbose
        self.master_fd, slave_fd = os.openpty()
        tty.setraw(slave_fd)  # before any byte is written (canopen.md §5.4); persists
        self.path = os.ttyname(slave_fd)
        os.close(slave_fd)  # the host opens the slave; EIO on the master tells when it left
        self.write_lock = threading.Lock()
        self.connected = False
        self.is_open = False
        self.listen_only = False
        self.timestamps = False
        self.threads = [threading.Thread(target=self._reader, name="slcan-rx", daemon=True),
                        threading.Thread(target=self._writer, name="slcan-tx", daemon=True)]

    def start(self):
        for t in self.threads:
            t.start()

    def close(self):
        for t in self.threads:
            t.join(timeout=2.0)
        os.close(self.master_fd)

    def _write(self, data):
        with self.write_lock:
            if not self.connected:
                return
            try:
                os.write(self.master_fd, data)
            except OSError as e:
                log.debug("slcan: write failed: %s", e)

    # host → adapter

    def _reader(self):
        buf = bytearray()
        discarding = False
        while not self.stop.is_set():
            r, _, _ = select.select([self.master_fd], [], [], 0.2)
            if not r:
                continue
            try:
                chunk = os.read(self.master_fd, 4096)
            except OSError as e:
                if e.errno != errno.EIO:
                    raise
                if self.connected:
                    self._host_gone()
                time.sleep(0.05)  # no host: poll for the next one
                continue
            if not self.connected:
                log.info("slcan: host opened %s", self.path)
                self.connected = True
            for b in chunk:
                if b in (0x0D, 0x07):  # a line ends at CR or BEL
                    if not discarding:
                        self._line(buf.decode("ascii", "replace"))
                    buf.clear()
                    discarding = False
                elif b == 0x0A:  # LF from CR-LF hosts
                    continue
                elif len(buf) >= self.MAX_LINE:
                    buf.clear()
                    discarding = True
                elif not discarding:
                    buf.append(b)

    def _host_gone(self):
        with self.write_lock:
            self.connected = False
            self.is_open = False
        # Bytes written in the last moments would wait in the PTY for the next host: drop them.
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
            termios.tcflush(fd, termios.TCIOFLUSH)
            os.close(fd)
        except OSError:
            pass
        log.info("slcan: host closed %s; channel closed", self.path)

    def _reply(self, ok, text=""):
        if ok:
            if text:
                self._write(text.encode() + b"\r")
            elif self.acks != "none":
                self._write(b"\r")
        elif self.acks != "none":
            self._write(b"\x07")

    def _line(self, line):
        if self.verbose:
            log.debug("slcan <- %r", line)
        if not line:
            return
        c = line[0]
        if c in "tTrR":
            self._frame_line(line)
        elif c == "S" and len(line) == 2 and line[1] in "012345678":
            self._reply(not self.is_open)
        elif c == "s" and len(line) in (5, 7) and set(line[1:]) <= self.HEX:
            self._reply(not self.is_open)
        elif line in ("O", "L"):
            ok = not self.is_open
            if ok:
                self.is_open, self.listen_only = True, line == "L"
                log.info("slcan: channel open%s", " (listen only)" if self.listen_only else "")
            self._reply(ok)
        elif line == "C":
            if self.is_open:
                log.info("slcan: channel closed by the host")
            self.is_open = False
            self._reply(True)
        elif line == "V":
            self._reply(True, "V0100")
        elif line == "v":
            self._reply(True, "v0100")
        elif line == "N":
            self._reply(True, "NPYDR")
        elif line == "F":
            self._reply(True, "F00")
        elif line in ("Z0", "Z1"):
            self.timestamps = line == "Z1"
            self._reply(True)
        elif c in "Mm" and len(line) == 9 and set(line[1:]) <= self.HEX:
            self._reply(True)
        else:
            self._reply(False)

    def _frame_line(self, line):
        kind = line[0]
        extended, remote = kind in "TR", kind in "rR"
        id_len = 8 if extended else 3
        try:
            if len(line) < 2 + id_len or not set(line[1:]) <= self.HEX:
                raise ValueError("malformed")
            can_id = int(line[1:1 + id_len], 16)
            dlc = int(line[1 + id_len])
            if dlc > 8 or can_id > (0x1FFFFFFF if extended else 0x7FF):
                raise ValueError("id or dlc")
            rest = line[2 + id_len:]
            if remote:
                if rest:
                    raise ValueError("trailing")
                data = b""
            else:
                if len(rest) != 2 * dlc:
                    raise ValueError("data length")
                data = bytes.fromhex(rest)
        except ValueError:
            self._reply(False)
            return
        if not self.is_open or self.listen_only:
            self._reply(False)
            return
        self.bus.send(can.Message(arbitration_id=can_id, is_extended_id=extended,
                                  is_remote_frame=remote, dlc=dlc, data=data))
        if self.acks == "lawicel":
            self._write(b"Z\r" if extended else b"z\r")
        else:
            self._reply(True)

    # adapter → host

    def _writer(self):
        while not self.stop.is_set():
            msg = self.bus.recv(timeout=0.2)
            if msg is None or msg.is_error_frame or not self.is_open:
                continue
            if msg.is_extended_id:
                line = f"{'R' if msg.is_remote_frame else 'T'}{msg.arbitration_id:08X}{msg.dlc}"
            else:
                line = f"{'r' if msg.is_remote_frame else 't'}{msg.arbitration_id:03X}{msg.dlc}"
            if not msg.is_remote_frame:
                line += bytes(msg.data).hex().upper()
            if self.timestamps:
                line += f"{int(time.monotonic() * 1000) % 60000:04X}"
            if self.verbose:
                log.debug("slcan -> %s", line)
            self._write(line.encode() + b"\r")


# ---------------------------------------------------------------------------------------------
# Shaft angles to `shaftcal sim serve --can none --control-socket PATH`


class ShaftReporter(threading.Thread):
    """Sends `set_shafts` JSON lines while any drive moves (at most every 20 ms) and once after
    they stop; reads and discards the replies (logging a refusal once). Socket errors are
    logged and the connection retried every second; the drives never wait for it."""

    PERIOD = 0.02

    def __init__(self, path, drives, stop):
        super().__init__(name="shafts", daemon=True)
        self.path, self.drives, self.stop = path, drives, stop
        self.sock = None
        self.rx = b""
        self.next_id = 1
        self.refusal_logged = False
        self.error_logged = None

    def _connect(self):
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        s.settimeout(1.0)
        s.connect(self.path)
        s.setblocking(False)
        self.sock, self.rx = s, b""
        self.error_logged = None
        log.info("shafts: connected to %s", self.path)

    def _drain(self):
        while True:
            try:
                chunk = self.sock.recv(4096)
            except BlockingIOError:
                return
            if not chunk:
                raise ConnectionError("the control socket closed")
            self.rx += chunk
            *lines, self.rx = self.rx.split(b"\n")
            for line in lines:
                try:
                    reply = json.loads(line)
                except ValueError:
                    continue
                if isinstance(reply, dict) and not reply.get("ok", True) \
                        and not self.refusal_logged:
                    self.refusal_logged = True
                    log.warning("shafts: set_shafts refused: %s", reply.get("error"))

    def run(self):
        pending = True  # report the positions once at start
        next_try = 0.0
        while not self.stop.wait(self.PERIOD):
            moving = any(d.moving() for d in self.drives)
            # A move that began and ended between two looks still leaves its drive elsewhere.
            unreported = any(d.cfg.shaft and d.shaft_deg() != d.reported_deg
                             for d in self.drives)
            if not (moving or pending or unreported):
                continue
            request = {"id": self.next_id, "cmd": "set_shafts"}
            sent = []
            for d in self.drives:
                if d.cfg.shaft:
                    deg = d.shaft_deg()
                    request[f"{d.cfg.shaft}_deg"] = deg
                    sent.append((d, deg))
            try:
                if self.sock is None:
                    if time.monotonic() < next_try:
                        continue
                    next_try = time.monotonic() + 1.0
                    self._connect()
                self.sock.sendall(json.dumps(request).encode() + b"\n")
                self.next_id += 1
                for d, deg in sent:
                    with d.lock:
                        d.reported_deg = deg
                self._drain()
                pending = moving  # one more line after the last move ends
            except (OSError, ConnectionError) as e:
                if self.error_logged != str(e):
                    self.error_logged = str(e)
                    log.warning("shafts: %s: %s (the drives carry on; retrying every second)",
                                self.path, e)
                if self.sock is not None:
                    self.sock.close()
                    self.sock = None
                pending = True


# ---------------------------------------------------------------------------------------------
# Command line and main


SHAFTS = ["ins_azimuth", "star_azimuth", "star_pitch"]


def per_node(text, n, convert, what):
    """One value for every node, or one per node separated by commas."""
    values = [convert(v) for v in text.split(",")]
    if len(values) == 1:
        return values * n
    if len(values) != n:
        raise SystemExit(f"--{what}: give one value or {n} (one per node), not {len(values)}")
    return values


def parse_limits(v):
    if v.strip().lower() in ("none", "0:0"):
        return None
    lo, hi = v.split(":")
    return float(lo), float(hi)


def parse_args(argv):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--bus", default="slcan-pty",
                   help="slcan-pty (default: an emulated SLCAN adapter on a pseudo-terminal) or "
                        "socketcan:IFACE")
    p.add_argument("--slcan-acks", choices=["cr", "lawicel", "none"], default="cr",
                   help="what the emulated adapter answers: CR/BEL like CANable (default), z/Z "
                        "after frames like Lawicel, or nothing (like python-can)")
    p.add_argument("--nodes", default="1,2,3",
                   help="node ids, in shaft order: INS azimuth, star azimuth, star pitch")
    p.add_argument("--device-name", default="PyDrive402",
                   help="0x1008 (one for all nodes or one per node; {node} is the node id)")
    p.add_argument("--serial-base", type=lambda v: int(v, 0), default=1000,
                   help="0x1018:04 = serial base + node id (default 1000: 1001, 1002, 1003)")
    p.add_argument("--vendor-id", type=lambda v: int(v, 0), default=0,
                   help="0x1018:01 (default 0: no CiA-assigned vendor, a test peer)")
    p.add_argument("--product-code", type=lambda v: int(v, 0), default=0x00402001)
    p.add_argument("--revision", type=lambda v: int(v, 0), default=0x00010000)
    p.add_argument("--counts-per-rev", default="131072", help="encoder counts per motor rev")
    p.add_argument("--gear-ratio", default="100,100,160", help="motor revs per shaft rev")
    p.add_argument("--direction", default="1", help="+1 or -1 per node")
    p.add_argument("--zero-offset-counts", default="0", help="counts at shaft angle 0")
    p.add_argument("--limits-deg", default="-371:371,-371:371,-86:86",
                   help="0x607D in shaft degrees, MIN:MAX per node, or none (0/0: no limits); "
                        "the default is bench-configs/default.toml's limits one degree wider")
    p.add_argument("--velocity-deg-s", default="30,30,20", help="0x6081 default, shaft deg/s")
    p.add_argument("--accel-deg-s2", default="60,60,40",
                   help="0x6083/0x6084 default, shaft deg/s^2 (0x6085 is four times it)")
    p.add_argument("--heartbeat-ms", type=int, default=100, help="0x1017 at power-on")
    p.add_argument("--time-scale", type=float, default=1.0,
                   help="motion runs this many times faster than wall time (default 1)")
    p.add_argument("--tick-ms", type=float, default=4.0,
                   help="period of the motion and TPDO processing, wall ms (default 4)")
    p.add_argument("--shafts-socket", metavar="PATH",
                   help="report shaft angles to this shaftcal sim serve control socket")
    p.add_argument("--ignore-stdin", action="store_true",
                   help="do not end when standard input closes")
    p.add_argument("-v", "--verbose", action="store_true", help="log every SLCAN line too")
    args = p.parse_args(argv)
    if not args.time_scale > 0:
        p.error("--time-scale must be > 0")
    return args


def node_configs(args):
    nodes = [int(v, 0) for v in args.nodes.split(",")]
    if len(set(nodes)) != len(nodes) or not all(1 <= n <= 127 for n in nodes):
        raise SystemExit("--nodes: distinct node ids 1..127")
    n = len(nodes)
    names = per_node(args.device_name, n, str, "device-name")
    cpr = per_node(args.counts_per_rev, n, float, "counts-per-rev")
    gear = per_node(args.gear_ratio, n, float, "gear-ratio")
    direction = per_node(args.direction, n, int, "direction")
    zero = per_node(args.zero_offset_counts, n, int, "zero-offset-counts")
    limits = per_node(args.limits_deg, n, parse_limits, "limits-deg")
    vel = per_node(args.velocity_deg_s, n, float, "velocity-deg-s")
    acc = per_node(args.accel_deg_s2, n, float, "accel-deg-s2")
    if any(d not in (1, -1) for d in direction):
        raise SystemExit("--direction: +1 or -1")
    return [NodeConfig(node, SHAFTS[i] if i < len(SHAFTS) else None,
                       device_name=names[i].replace("{node}", str(node)),
                       vendor_id=args.vendor_id, product_code=args.product_code,
                       revision=args.revision, serial=args.serial_base + node,
                       counts_per_rev=cpr[i], gear_ratio=gear[i], direction=direction[i],
                       zero_offset_counts=zero[i], limits_deg=limits[i],
                       velocity_deg_s=vel[i], accel_deg_s2=acc[i],
                       heartbeat_ms=args.heartbeat_ms)
            for i, node in enumerate(nodes)]


def main(argv=None):
    args = parse_args(sys.argv[1:] if argv is None else argv)
    logging.basicConfig(stream=sys.stderr, level=logging.DEBUG if args.verbose else logging.INFO,
                        format="canopen_drives: %(message)s")
    for noisy in ("canopen", "can"):  # the libraries log every SDO transfer at INFO
        logging.getLogger(noisy).setLevel(logging.WARNING)
    configs = node_configs(args)

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())

    # The drives see only classic 11-bit frames (29-bit frames are not CANopen's).
    only_11_bit = [{"can_id": 0, "can_mask": 0, "extended": False}]
    adapter = None
    network = canopen.Network()
    if args.bus == "slcan-pty":
        channel = f"canopen_drives-{os.getpid()}"
        bridge = can.Bus(interface="virtual", channel=channel)
        adapter = SlcanAdapter(bridge, args.slcan_acks, stop, args.verbose)
        network.connect(interface="virtual", channel=channel, can_filters=only_11_bit)
        endpoint = {"slcan": adapter.path}
    elif args.bus.startswith("socketcan:"):
        iface = args.bus.split(":", 1)[1]
        try:
            network.connect(interface="socketcan", channel=iface, can_filters=only_11_bit)
        except OSError as e:
            raise SystemExit(f"--bus {args.bus}: cannot open {iface}: {e} (is it up? "
                             f"sudo ip link add dev {iface} type vcan; "
                             f"sudo ip link set {iface} up)")
        endpoint = {"socketcan": iface}
    else:
        raise SystemExit(f"--bus {args.bus}: use slcan-pty or socketcan:IFACE")

    start = time.monotonic()
    clock = lambda: (time.monotonic() - start) * args.time_scale  # noqa: E731 (motion time)
    drives = [Drive(network, cfg, clock) for cfg in configs]
    for d in drives:
        log.info("%s: %s, serial %d, 0x607D %d..%d counts, %.2f counts/deg", d.name,
                 d.cfg.device_name, d.cfg.serial, *d.cfg.limit_counts(), d.cfg.counts_per_degree)
        d.power_on()

    def fault_all(*_):
        for d in drives:
            d.fault_request = 0x1000  # taken by the tick thread, not in the signal handler
    signal.signal(signal.SIGUSR1, fault_all)

    def ticker():
        period = args.tick_ms / 1000.0
        while not stop.wait(period):
            for d in drives:
                try:
                    d.tick()
                except Exception:  # keep the other drives running; say what broke
                    log.exception("%s: tick failed", d.name)
    threads = [threading.Thread(target=ticker, name="tick", daemon=True)]
    if args.shafts_socket:
        for d in drives:
            d.awaits_report = bool(d.cfg.shaft)
        threads.append(ShaftReporter(args.shafts_socket, drives, stop))
    if not args.ignore_stdin:
        def stdin_watch():
            while os.read(0, 4096):
                pass
            log.info("standard input closed")
            stop.set()
        threads.append(threading.Thread(target=stdin_watch, name="stdin", daemon=True))
    if adapter is not None:
        adapter.start()
    for t in threads:
        t.start()

    print(json.dumps({**endpoint, "nodes": [c.node_id for c in configs]}), flush=True)
    sys.stdout = sys.stderr  # nothing else may reach standard output
    log.info("serving %s, time scale %g", json.dumps(endpoint), args.time_scale)

    while not stop.wait(0.5):
        pass
    log.info("stopping")
    threads[0].join(timeout=2.0)
    for d in drives:
        d.node.nmt.stop_heartbeat()
    network.disconnect()
    if adapter is not None:
        adapter.close()
        adapter.bus.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
