#!/usr/bin/python3
"""A PLC for the pmdd Modbus tests (pymodbus client): runs the handshake of
docs/plc-register-map.md once and prints what it read as one JSON line.

usage: plc_client.py PORT WAFER_ID KIND [--abort-after-busy]
       plc_client.py PORT --latency N   START to BUSY, N times (each then
                                        aborted and reset): median and max ms
"""
import json
import math
import struct
import sys
import time

from pymodbus.client import ModbusTcpClient

UNIT = 1


def wait_for(c, di, level, timeout):
    end = time.time() + timeout
    while time.time() < end:
        bits = c.read_discrete_inputs(0, 6, slave=UNIT).bits
        if bool(bits[di]) == level:
            return True
        time.sleep(0.02)
    return False


def text_registers(text, count):
    raw = text.encode("ascii").ljust(2 * count, b"\0")
    return [raw[2 * i] << 8 | raw[2 * i + 1] for i in range(count)]


def f32(regs, i):  # ABCD: high word first; NaN (no value) as null, which JSON has
    v = struct.unpack(">f", struct.pack(">HH", regs[i], regs[i + 1]))[0]
    return None if math.isnan(v) else v


def latency(port, n):
    """START to BUSY as a PLC sees it: the START coil written, then the
    discrete inputs read back to back until BUSY is set."""
    c = ModbusTcpClient("127.0.0.1", port=port, timeout=3)
    if not c.connect():
        print(json.dumps({"error": "no connection"}))
        return 1
    c.write_registers(0, [1, 0] + text_registers("sim-300-80", 16) + text_registers("LAT", 8) + [0], slave=UNIT)
    ms = []
    for _ in range(n):
        if not wait_for(c, 0, True, 30):
            print(json.dumps({"error": "not READY"}))
            return 1
        t0 = time.perf_counter()
        c.write_coil(0, True, slave=UNIT)
        while not c.read_discrete_inputs(0, 6, slave=UNIT).bits[1]:
            if time.perf_counter() - t0 > 5:
                print(json.dumps({"error": "no BUSY"}))
                return 1
        ms.append((time.perf_counter() - t0) * 1000)
        c.write_coil(1, True, slave=UNIT)
        wait_for(c, 3, True, 30)
        c.write_coil(1, False, slave=UNIT)
        c.write_coil(0, False, slave=UNIT)
        c.write_coil(2, True, slave=UNIT)
        wait_for(c, 0, True, 10)
        c.write_coil(2, False, slave=UNIT)
        time.sleep(0.06)
    ms.sort()
    print(json.dumps({"n": n, "median_ms": ms[len(ms) // 2], "max_ms": ms[-1], "mean_ms": sum(ms) / len(ms)}))
    c.close()
    return 0


def main():
    if sys.argv[2] == "--latency":
        return latency(int(sys.argv[1]), int(sys.argv[3]))
    port, wafer, kind = int(sys.argv[1]), sys.argv[2], int(sys.argv[3])
    abort = "--abort-after-busy" in sys.argv
    c = ModbusTcpClient("127.0.0.1", port=port, timeout=3)
    if not c.connect():
        print(json.dumps({"error": "no connection"}))
        return 1
    out = {}
    out["ready_before"] = wait_for(c, 0, True, 30)
    counter_before = c.read_input_registers(2, 1, slave=UNIT).registers[0]
    regs = [1, 7] + text_registers(wafer, 16) + text_registers("LOT-A", 8) + [kind]
    c.write_registers(0, regs, slave=UNIT)
    c.write_coil(0, True, slave=UNIT)
    out["busy"] = wait_for(c, 1, True, 10)
    out["ready_while_busy"] = bool(c.read_discrete_inputs(0, 6, slave=UNIT).bits[0])
    if abort:
        c.write_coil(1, True, slave=UNIT)
        out["error"] = wait_for(c, 3, True, 60)
        out["error_code"] = c.read_input_registers(1, 1, slave=UNIT).registers[0]
        c.write_coil(1, False, slave=UNIT)
        c.write_coil(0, False, slave=UNIT)
        c.write_coil(2, True, slave=UNIT)
        out["ready_after_reset"] = wait_for(c, 0, True, 10)
        c.write_coil(2, False, slave=UNIT)
    else:
        done = False
        end = time.time() + 300
        while time.time() < end:
            bits = c.read_discrete_inputs(0, 6, slave=UNIT).bits
            if bits[2] or bits[3]:
                done = bool(bits[2])
                break
            time.sleep(0.05)
        out["done"] = done
        ir = c.read_input_registers(0, 22, slave=UNIT).registers
        out["counter_delta"] = (ir[2] - counter_before) % 65536
        out["error_code"] = ir[1]
        out["stress_mean_mpa"] = f32(ir, 7)
        out["sigma_x_mpa"] = f32(ir, 9)
        out["sigma_y_mpa"] = f32(ir, 11)
        out["bow_um"] = f32(ir, 13)
        out["warp_um"] = f32(ir, 15)
        out["radius_m"] = f32(ir, 17)
        out["judgement"] = ir[19]
        out["measurement_id"] = ir[20] << 16 | ir[21]
        c.write_coil(0, False, slave=UNIT)
        out["ready_after"] = wait_for(c, 0, True, 10)
        out["done_after"] = bool(c.read_discrete_inputs(0, 6, slave=UNIT).bits[2])
    print(json.dumps(out))
    c.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
