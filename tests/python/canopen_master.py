"""An independent CANopen master (PyPI python-can + canopen) against simulated drive node 3.

    python3 tests/python/canopen_master.py IFACE [TARGET_COUNTS]

Runs on the SocketCAN interface IFACE (e.g. vcan0) with canopen's own NMT master, SDO client
and EMCY consumer, nothing of shaftcal's. Prints one JSON line per phase on standard output and,
before each phase after the first, reads one line from standard input: the driver (the Rust
test tests/can_socketcan.rs) injects a fault through the simulator's control channel and then
writes that line. A failed check raises: a traceback on standard error and a non-zero exit.

Phases (docs/simulator.md §5, §8.2):

  1. "move": heartbeat, NMT operational, 0x1000, 0x1008 (segmented), 0x1018:01..04, the CiA 402
     state machine to Operation enabled in profile position mode, a move to TARGET_COUNTS
     (default 582542, +10 degrees of the pitch shaft), 0x6064, then disable.
  2. "fault" (after a drive_fault was injected): the EMCY with its code, 0x6041 in Fault,
     0x603F and 0x1001.
  3. "heartbeat_loss" (after heartbeat_loss was injected): canopen's heartbeat wait times out.
  4. "cleared" (after clear): heartbeats again; a fault reset gives Switch on disabled and an
     EMCY error reset.

Every wait is bounded by a timeout far above what the simulator needs, so that a broken
simulator fails the run instead of hanging it; none of them fires when things work.
"""

import json
import struct
import sys
import time

import canopen

NODE = 3
# Upper bound of any wait for something that must happen (slow emulated VMs included).
LONG = 30.0
# How long without a heartbeat counts as "heartbeats stopped": ten 0x1017 periods (100 ms).
HEARTBEAT_SILENCE = 1.0


def main():
    iface = sys.argv[1]
    target = int(sys.argv[2]) if len(sys.argv) > 2 else 582542

    net = canopen.Network()
    net.connect(interface="socketcan", channel=iface)
    try:
        node = canopen.RemoteNode(NODE, canopen.ObjectDictionary())  # raw SDO, no EDS
        net.add_node(node)
        # The emulated VM can be slow; the simulator answers within milliseconds.
        node.sdo.RESPONSE_TIMEOUT = 5.0
        emit(phase_move(net, node, target))
        wait_for_driver()
        emit(phase_fault(node))
        wait_for_driver()
        emit(phase_heartbeat_loss(node))
        wait_for_driver()
        emit(phase_cleared(node))
    finally:
        net.disconnect()


def emit(obj):
    print(json.dumps(obj), flush=True)


def wait_for_driver():
    line = sys.stdin.readline()
    if not line:
        raise SystemExit("standard input closed before the next phase")


def upload(node, index, sub=0):
    return node.sdo.upload(index, sub)


def u8(node, index, sub=0):
    return struct.unpack("<B", upload(node, index, sub))[0]


def u16(node, index, sub=0):
    return struct.unpack("<H", upload(node, index, sub))[0]


def u32(node, index, sub=0):
    return struct.unpack("<I", upload(node, index, sub))[0]


def i32(node, index, sub=0):
    return struct.unpack("<i", upload(node, index, sub))[0]


def put(node, index, fmt, value, sub=0):
    node.sdo.download(index, sub, struct.pack(fmt, value))


def wait_until(what, poll, done, interval=0.005):
    """Polls until done(value); returns the value. Fails after LONG seconds."""
    end = time.monotonic() + LONG
    while True:
        value = poll()
        if done(value):
            return value
        if time.monotonic() > end:
            raise AssertionError(f"{what}: still {value!r} after {LONG} s")
        time.sleep(interval)


def wait_for_nmt_state(node, state):
    """Waits for a heartbeat that reports `state` (a heartbeat sent before an NMT command may
    still report the old one)."""
    end = time.monotonic() + LONG
    while True:
        node.nmt.wait_for_heartbeat(timeout=LONG)
        if node.nmt.state == state:
            return
        if time.monotonic() > end:
            raise AssertionError(f"NMT state {node.nmt.state}, not {state}, after {LONG} s")


# CiA 402 statusword (docs/protocols/canopen.md §2.4): state bits under the mask 0x6F
# (0x4F for the states where bit 5, quick stop, is not defined).
def is_state(sw, name):
    mask, value = {
        "switch_on_disabled": (0x4F, 0x40),
        "ready_to_switch_on": (0x6F, 0x21),
        "switched_on": (0x6F, 0x23),
        "operation_enabled": (0x6F, 0x27),
        "fault": (0x4F, 0x08),
    }[name]
    return sw & mask == value


def phase_move(net, node, target):
    out = {"phase": "move"}
    out["heartbeat_state"] = node.nmt.wait_for_heartbeat(timeout=LONG)
    node.nmt.state = "OPERATIONAL"  # NMT start (0x000: 01 03)
    wait_for_nmt_state(node, "OPERATIONAL")
    out["nmt_state"] = node.nmt.state

    out["device_type"] = u32(node, 0x1000)
    # 0x1008 is longer than 4 bytes: a segmented upload. The raw responses on 0x583 show it.
    responses = []

    def listen(can_id, data, timestamp):
        responses.append(bytes(data))

    net.subscribe(0x580 + NODE, listen)
    name = upload(node, 0x1008)
    net.unsubscribe(0x580 + NODE, listen)
    out["device_name"] = name.decode("ascii")
    out["device_name_initiate_scs"] = responses[0][0] if responses else None
    out["device_name_segments"] = len(responses) - 1
    out["identity_entries"] = u8(node, 0x1018, 0)
    out["identity"] = [u32(node, 0x1018, sub) for sub in (1, 2, 3, 4)]

    sw = u16(node, 0x6041)
    out["statusword_initial"] = sw
    assert is_state(sw, "switch_on_disabled"), hex(sw)
    put(node, 0x6060, "<b", 1)  # profile position
    out["mode_display"] = struct.unpack("<b", upload(node, 0x6061))[0]
    steps = []
    for cw, state in ((0x06, "ready_to_switch_on"), (0x07, "switched_on"),
                      (0x0F, "operation_enabled")):
        put(node, 0x6040, "<H", cw)
        sw = wait_until(state, lambda: u16(node, 0x6041), lambda s, st=state: is_state(s, st))
        steps.append(sw)
    out["statusword_steps"] = steps

    put(node, 0x607A, "<i", target)
    put(node, 0x6040, "<H", 0x1F)  # new set-point (bit 4 rising)
    wait_until("set-point acknowledge (6041 bit 12)", lambda: u16(node, 0x6041),
               lambda s: s & 0x1000)
    put(node, 0x6040, "<H", 0x0F)  # bit 4 cleared: acknowledge falls
    sw = wait_until("target reached (6041 bit 10), acknowledge low",
                    lambda: u16(node, 0x6041), lambda s: s & 0x1400 == 0x0400)
    out["target"] = target
    out["statusword_reached"] = sw
    out["position_actual"] = i32(node, 0x6064)
    out["position_demand"] = i32(node, 0x6062)

    put(node, 0x6040, "<H", 0x06)  # shutdown: Ready to switch on
    wait_until("ready to switch on", lambda: u16(node, 0x6041),
               lambda s: is_state(s, "ready_to_switch_on"))
    put(node, 0x6040, "<H", 0x00)  # disable voltage: Switch on disabled
    out["statusword_disabled"] = wait_until(
        "switch on disabled", lambda: u16(node, 0x6041),
        lambda s: is_state(s, "switch_on_disabled"))
    out["position_after_disable"] = i32(node, 0x6064)
    out["emcy_before_fault"] = [e.code for e in node.emcy.log]
    return out


def phase_fault(node):
    out = {"phase": "fault"}
    # The EMCY may have arrived before the driver's line: look in canopen's log, don't wait
    # for a new one.
    emcy = wait_until("EMCY from node 3", lambda: list(node.emcy.log), lambda log: log)
    out["emcy"] = [[e.code, e.register, e.data.hex()] for e in emcy]
    out["emcy_active"] = [e.code for e in node.emcy.active]
    out["statusword"] = wait_until("Fault", lambda: u16(node, 0x6041),
                                   lambda s: is_state(s, "fault"))
    out["error_code"] = u16(node, 0x603F)
    out["error_register"] = u8(node, 0x1001)
    return out


def phase_heartbeat_loss(node):
    out = {"phase": "heartbeat_loss"}
    # Heartbeats already on the wire when the fault was injected may still come in; after
    # them, canopen's wait must time out.
    late = 0
    while True:
        try:
            node.nmt.wait_for_heartbeat(timeout=HEARTBEAT_SILENCE)
        except canopen.nmt.NmtError as e:
            out["timed_out"] = True
            out["error"] = str(e)
            break
        late += 1
        if late > 3:
            out["timed_out"] = False
            break
    out["late_heartbeats"] = late
    # SDO still works without the heartbeat (§8.2).
    out["statusword"] = u16(node, 0x6041)
    return out


def phase_cleared(node):
    out = {"phase": "cleared"}
    out["heartbeat_state"] = node.nmt.wait_for_heartbeat(timeout=LONG)
    # `clear` leaves a latched fault: the master resets it (controlword bit 7 rising).
    out["statusword_before_reset"] = u16(node, 0x6041)
    n = len(node.emcy.log)
    put(node, 0x6040, "<H", 0x80)
    out["statusword"] = wait_until("switch on disabled after the fault reset",
                                   lambda: u16(node, 0x6041),
                                   lambda s: is_state(s, "switch_on_disabled"))
    reset = wait_until("EMCY error reset", lambda: node.emcy.log[n:], lambda log: log)
    out["emcy_after_reset"] = [[e.code, e.register, e.data.hex()] for e in reset]
    out["emcy_active"] = [e.code for e in node.emcy.active]
    out["error_code"] = u16(node, 0x603F)
    out["error_register"] = u8(node, 0x1001)
    put(node, 0x6040, "<H", 0x00)
    return out


if __name__ == "__main__":
    main()
