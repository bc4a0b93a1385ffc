"""An independent GeoCOM client over TCP: the PyPI package `geocompy` (1.0.0) talks to the
simulated theodolite that tests/geocom_python_tcp.rs serves, and prints what it read as one JSON
line. Usage: python3 geocompy_client.py HOST PORT.

Every call's return code is printed with its values, so the Rust test can say which RPC failed.
"""

import json
import sys

from geocompy.communication import open_socket
from geocompy.geo import GeoCom
from geocompy.geo.gcdata import Inclination


def result(response, convert=lambda p: p):
    """The return code's name and the converted parameters (None if there are none)."""
    params = response.params
    return {
        "code": response.error.name,
        "value": None if params is None else convert(params),
    }


def angles(params):
    return [float(a) for a in params]


def angle_complete(params):
    hz, v, _acc, _t, cross, length, _iacc, _it, face = params
    return {
        "hz": float(hz),
        "v": float(v),
        "cross": float(cross),
        "length": float(length),
        "face": face.name,
    }


def main():
    host, port = sys.argv[1], int(sys.argv[2])
    out = {}
    with open_socket(host, port, "tcp", timeout=10) as conn:
        # The constructor checks the link (COM_NullProc) and syncs the double precision.
        tps = GeoCom(conn, attempts=1)
        out["synced_precision"] = tps.precision
        out["name"] = result(tps.csv.get_instrument_name())
        out["serial"] = result(tps.csv.get_serial_number())
        out["firmware"] = result(tps.csv.get_firmware_version(), list)
        out["geocom"] = result(tps.com.get_geocom_version(), list)
        out["precision"] = result(tps.com.get_double_precision())
        out["set_precision"] = result(tps.com.set_double_precision(12))
        out["precision_after"] = result(tps.com.get_double_precision())
        out["angle"] = result(tps.tmc.get_angle(Inclination.MEASURE), angles)
        out["face_one"] = result(
            tps.tmc.get_angle_inclination(Inclination.MEASURE), angle_complete
        )
        out["change_face"] = result(tps.aut.change_face())
        out["face_after"] = result(tps.tmc.get_face(), lambda f: f.name)
        out["face_two"] = result(
            tps.tmc.get_angle_inclination(Inclination.MEASURE), angle_complete
        )
    print(json.dumps(out))


if __name__ == "__main__":
    main()
