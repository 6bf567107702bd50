#!/usr/bin/python3
"""A Modbus TCP remote-I/O module for the modbus stage tests (pymodbus).

Coils 0..31 are the module's outputs. Discrete inputs 0..7 are wired back to
coils 16..23, as a test fixture's loopback cable would be: writing coil 16
drives input 0. Addresses beyond the blocks answer with Modbus exception 2
(illegal data address). Stop answering: send the process SIGSTOP.

usage: modbus_io_server.py PORT
"""
import asyncio
import logging
import sys

from pymodbus.datastore import ModbusSequentialDataBlock, ModbusServerContext, ModbusSlaveContext
from pymodbus.server import StartAsyncTcpServer

COILS = ModbusSequentialDataBlock(0, [False] * 32)


class LoopbackInputs(ModbusSequentialDataBlock):
    def getValues(self, address, count=1):  # noqa: N802 (pymodbus API)
        return COILS.getValues(16 + address, count)


def main():
    port = int(sys.argv[1])
    # Exception answers are what some tests ask for: not worth a log line.
    logging.getLogger("pymodbus").setLevel(logging.CRITICAL)
    slave = ModbusSlaveContext(di=LoopbackInputs(0, [False] * 8), co=COILS,
                               hr=ModbusSequentialDataBlock(0, [0] * 8),
                               ir=ModbusSequentialDataBlock(0, [0] * 8), zero_mode=True)
    context = ModbusServerContext(slaves={1: slave}, single=False)
    asyncio.run(StartAsyncTcpServer(context=context, address=("127.0.0.1", port)))


if __name__ == "__main__":
    main()
