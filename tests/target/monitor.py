#!/usr/bin/env python3
"""Sends one command to QEMU's human monitor (HMP) on a unix socket and prints
its reply. Exit 0 when the command ran and printed nothing that looks like an
error, 1 otherwise (the reply, or the reason, on stderr).

    monitor.py SOCKET 'screendump /path/to/file.ppm'
"""
import socket
import sys

PROMPT = b"(qemu) "


def read_to_prompt(sock: socket.socket) -> bytes:
    data = b""
    while not data.endswith(PROMPT):
        chunk = sock.recv(65536)
        if not chunk:
            raise ConnectionError("monitor closed the connection")
        data += chunk
    return data


def main() -> int:
    if len(sys.argv) != 3:
        print("usage: monitor.py SOCKET COMMAND", file=sys.stderr)
        return 2
    path, command = sys.argv[1], sys.argv[2]
    try:
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as sock:
            sock.settimeout(30)
            sock.connect(path)
            read_to_prompt(sock)  # banner
            sock.sendall(command.encode() + b"\n")
            reply = read_to_prompt(sock).decode(errors="replace")
    except (OSError, ConnectionError) as e:
        print(f"qemu monitor {path}: {e}", file=sys.stderr)
        return 1
    # HMP echoes the command line (with terminal escapes); keep the rest.
    lines = [l.strip() for l in reply.replace("\r", "\n").split("\n")]
    lines = [l for l in lines if l and not l.startswith("(qemu)") and "\x1b" not in l
             and l != command]
    if lines:
        print(" ".join(lines), file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
