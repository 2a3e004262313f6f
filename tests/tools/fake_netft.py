#!/usr/bin/python3
"""A stand-in for an ATI Net F/T on 127.0.0.1: RDT over UDP and netftapi2.xml over HTTP.

    fake_netft.py --port-file FILE [--rdt-port P] [--http-port Q] [--force FX,FY,FZ] [--log FILE]

RDT (Net F/T manual, 9.1): a request is 8 bytes, big-endian: header 0x1234, command, sample
count. Command 0x0002 streams that many records (0: until stopped) at --rate Hz to the
requester; 0x0000 stops its stream; 0x0042 sets the software bias (the current reading
becomes zero). A record is 36 bytes, big-endian: rdt_sequence, ft_sequence, status
(uint32), then Fx, Fy, Fz, Tx, Ty, Tz in counts (int32): the force --force [N] times
--counts-per-force, the torque zero. HTTP: GET /netftapi2.xml gives cfgcpf and cfgcpt
(the counts per unit) as the sensor's web server does. Port 0 picks a free one; when both
listen, "RDT_PORT HTTP_PORT" is written to --port-file. --log gets one line per request: the
client, the bytes in hex, and the fields decoded. Standard library only; stops on SIGTERM.
"""

import argparse
import http.server
import os
import signal
import socket
import struct
import sys
import threading
import time


class Sensor:
    def __init__(self, args):
        self.force = [float(v) for v in args.force.split(",")]
        self.cpf, self.cpt, self.rate = args.counts_per_force, args.counts_per_torque, args.rate
        self.bias = [0, 0, 0]
        self.rdt_seq = 0
        self.streams = {}  # client address -> threading.Event (set: stop)
        self.lock = threading.Lock()
        self.log = open(args.log, "a", buffering=1) if args.log else None

    def counts(self):
        return [int(round(f * self.cpf)) - b for f, b in zip(self.force, self.bias)]

    def record(self):
        with self.lock:
            self.rdt_seq += 1
            c = self.counts()
            return struct.pack(">III6i", self.rdt_seq, self.rdt_seq, 0, c[0], c[1], c[2], 0, 0, 0)

    def stream(self, sock, addr, samples, stop):
        sent, period = 0, 1.0 / self.rate
        next_t = time.monotonic()
        while not stop.is_set() and (samples == 0 or sent < samples):
            try:
                sock.sendto(self.record(), addr)
            except OSError:
                break
            sent += 1
            next_t += period
            time.sleep(max(0.0, next_t - time.monotonic()))

    def request(self, sock, data, addr):
        fields = struct.unpack(">HHI", data[:8]) if len(data) >= 8 else None
        if self.log:
            print(f"rdt {addr[0]}:{addr[1]} {data.hex()} {fields}", file=self.log)
        if fields is None or fields[0] != 0x1234:
            return
        _, command, samples = fields
        if command in (0x0000, 0x0002):
            with self.lock:
                old = self.streams.pop(addr, None)
            if old:
                old.set()
        if command == 0x0002:
            stop = threading.Event()
            with self.lock:
                self.streams[addr] = stop
            threading.Thread(target=self.stream, args=(sock, addr, samples, stop), daemon=True).start()
        elif command == 0x0042:
            with self.lock:
                self.bias = [int(round(f * self.cpf)) for f in self.force]


def serve_rdt(sensor, sock):
    while True:
        data, addr = sock.recvfrom(64)
        sensor.request(sock, data, addr)


def http_handler(sensor):
    class Handler(http.server.BaseHTTPRequestHandler):
        def do_GET(self):
            if sensor.log:
                print(f"http {self.path}", file=sensor.log)
            if self.path.split("?")[0] != "/netftapi2.xml":
                self.send_error(404)
                return
            body = ("<?xml version=\"1.0\" encoding=\"utf-8\"?>\n<netft>\n<cfgcpf>%d</cfgcpf>\n"
                    "<cfgcpt>%d</cfgcpt>\n<cfgfu>2</cfgfu>\n<cfgtu>3</cfgtu>\n</netft>\n" % (sensor.cpf, sensor.cpt)).encode()
            self.send_response(200)
            self.send_header("Content-Type", "text/xml")
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, *args):
            pass
    return Handler


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--port-file", required=True, help="file to write 'RDT_PORT HTTP_PORT' to once listening")
    p.add_argument("--rdt-port", type=int, default=0)
    p.add_argument("--http-port", type=int, default=0)
    p.add_argument("--force", default="0,0,0", help="Fx,Fy,Fz [N] every record reports")
    p.add_argument("--counts-per-force", type=int, default=1000000)
    p.add_argument("--counts-per-torque", type=int, default=1000000)
    p.add_argument("--rate", type=float, default=500.0, help="records per second of a stream")
    p.add_argument("--log", help="append one line per request")
    a = p.parse_args()
    sensor = Sensor(a)
    rdt = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rdt.bind(("127.0.0.1", a.rdt_port))
    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", a.http_port), http_handler(sensor))
    threading.Thread(target=serve_rdt, args=(sensor, rdt), daemon=True).start()
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    tmp = a.port_file + ".tmp"
    with open(tmp, "w") as f:
        f.write(f"{rdt.getsockname()[1]} {httpd.server_address[1]}\n")
    os.replace(tmp, a.port_file)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    while True:
        time.sleep(3600)


if __name__ == "__main__":
    main()
