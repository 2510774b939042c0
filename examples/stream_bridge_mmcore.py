#!/usr/bin/env python3
"""A stream-camera bridge for microinject: any camera Micro-Manager drives.

microinject's `stream` camera asks for one frame at a time over a local
socket (the protocol is in crates/devices/README.md): it sends b"GRAB", the
bridge snaps an image *after* the request arrived and answers b"MONO" with
width, height and a frame counter (little-endian u32, u32, u64) and then the
8-bit grey pixels, or b"FAIL" with a length and a UTF-8 reason.

With Micro-Manager (pip install pymmcore; the device adapters come with a
Micro-Manager install):

    python3 stream_bridge_mmcore.py --listen 127.0.0.1:7070 \
        --adapters "C:/Program Files/Micro-Manager-2.0" --config MMConfig.cfg

and in rig.toml:

    [camera]
    kind = "stream"
    address = "127.0.0.1:7070"
    width = 1280        # the camera's frame size, as the bridge sends it
    height = 1024

`--synthetic` serves a moving test pattern instead, with no Micro-Manager,
to try the link. Frames deeper than 8 bits are scaled to 8 bits by the
camera's bit depth; colour (RGB32) is turned into grey.
"""

import argparse
import socket
import struct
import sys

GRAB, MONO, FAIL = b"GRAB", b"MONO", b"FAIL"


def recv_exact(conn, n):
    """n bytes, or None when the client closed the connection."""
    buf = b""
    while len(buf) < n:
        part = conn.recv(n - len(buf))
        if not part:
            return None
        buf += part
    return buf


class MicroManagerCamera:
    """Snaps one image per request through pymmcore."""

    def __init__(self, adapters, config):
        import pymmcore  # only needed for a real camera

        self.core = pymmcore.CMMCore()
        self.core.setDeviceAdapterSearchPaths([adapters])
        self.core.loadSystemConfiguration(config)
        self.depth = self.core.getImageBitDepth()

    def snap(self):
        """(width, height, grey bytes) of an image exposed from now on."""
        self.core.snapImage()  # the exposure starts here, after the request
        img = self.core.getImage()
        h, w = img.shape[:2]
        if img.ndim == 3 or img.dtype.itemsize == 4:  # RGB32 / BGRA: a luma of it
            rgb = img.view("uint8").reshape(h, w, 4)[..., :3].astype("float32")
            grey = rgb @ [0.114, 0.587, 0.299]  # Micro-Manager stores BGR(A)
            return w, h, grey.clip(0, 255).astype("uint8").tobytes()
        if img.dtype.itemsize == 2:  # 10-16 bit mono: keep the top 8 bits
            shift = max(self.depth - 8, 0)
            return w, h, (img >> shift).clip(0, 255).astype("uint8").tobytes()
        return w, h, img.astype("uint8").tobytes()


class SyntheticCamera:
    """A moving gradient, to try the link without a camera."""

    def __init__(self, width, height):
        self.width, self.height, self.n = width, height, 0

    def snap(self):
        self.n += 1
        row = bytes((x + self.n) % 256 for x in range(self.width))
        return self.width, self.height, row * self.height


def serve_client(conn, camera):
    seq = 0
    while True:
        req = recv_exact(conn, 4)
        if req is None:
            return
        if req != GRAB:
            print(f"bridge: bad request {req!r}, closing", file=sys.stderr)
            return
        try:
            w, h, pixels = camera.snap()
            reply = MONO + struct.pack("<IIQ", w, h, seq) + pixels
        except Exception as e:  # the rig gets the reason, the bridge goes on
            text = str(e).encode("utf-8")[:4096]
            reply = FAIL + struct.pack("<I", len(text)) + text
        conn.sendall(reply)
        seq += 1


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--listen", default="127.0.0.1:7070", help="HOST:PORT on this machine, or unix:PATH")
    ap.add_argument("--adapters", help="the Micro-Manager directory with the device adapters")
    ap.add_argument("--config", help="a Micro-Manager hardware configuration (.cfg)")
    ap.add_argument("--synthetic", metavar="WxH", help="serve a test pattern of this size instead")
    args = ap.parse_args()

    if args.synthetic:
        w, h = (int(v) for v in args.synthetic.lower().split("x"))
        camera = SyntheticCamera(w, h)
    elif args.adapters and args.config:
        camera = MicroManagerCamera(args.adapters, args.config)
    else:
        ap.error("give --adapters and --config (a Micro-Manager camera) or --synthetic WxH")

    if args.listen.startswith("unix:"):
        server = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        server.bind(args.listen[len("unix:"):])
    else:
        host, port = args.listen.rsplit(":", 1)
        server = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_STREAM)
        server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        server.bind((host.strip("[]"), int(port)))
    server.listen(1)
    print(f"bridge: listening on {args.listen}", flush=True)
    while True:  # one rig at a time; the next connects when it leaves
        conn, _ = server.accept()
        with conn:
            serve_client(conn, camera)


if __name__ == "__main__":
    main()
