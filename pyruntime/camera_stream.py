"""The virtual robot's camera: rendered omni frames served as MJPEG over HTTP on 127.0.0.1.

``multipart/x-mixed-replace`` with one JPEG per part, the stream format of network
cameras, which OpenCV's ``VideoCapture`` opens by URL (its FFmpeg backend).  Standard
library HTTP server (``http.server``, one thread per client); every client gets the newest
frame, a slow client skips frames instead of queueing them (as a camera does).
"""

from __future__ import annotations

import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

BOUNDARY = "wmrframe"
PATH = "/stream.mjpg"


class MjpegServer:
    """Serve the latest published JPEG to every client of http://127.0.0.1:PORT/stream.mjpg."""

    def __init__(self, host: str = "127.0.0.1", port: int = 0):
        self._cond = threading.Condition()
        self._jpeg, self._seq, self._closed = None, 0, False
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *a):      # quiet: the virtual robot prints its own status
                pass

            def do_GET(self):
                if self.path != PATH:
                    self.send_error(404)
                    return
                self.send_response(200)
                self.send_header("Content-Type", f"multipart/x-mixed-replace; boundary={BOUNDARY}")
                self.send_header("Cache-Control", "no-cache")
                self.end_headers()
                seen = 0
                try:
                    while True:
                        jpeg, seen = server.wait_frame(seen)
                        if jpeg is None:
                            return
                        self.wfile.write(f"--{BOUNDARY}\r\nContent-Type: image/jpeg\r\n"
                                         f"Content-Length: {len(jpeg)}\r\n\r\n".encode())
                        self.wfile.write(jpeg)
                        self.wfile.write(b"\r\n")
                        self.wfile.flush()
                except (BrokenPipeError, ConnectionResetError):
                    return

        self.httpd = ThreadingHTTPServer((host, port), Handler)
        self.httpd.daemon_threads = True
        self._thread = threading.Thread(target=self.httpd.serve_forever, name="mjpeg", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        host, port = self.httpd.server_address[:2]
        return f"http://{host}:{port}{PATH}"

    def publish(self, jpeg: bytes) -> None:
        """Make jpeg the current frame and wake the clients."""
        with self._cond:
            self._jpeg, self._seq = jpeg, self._seq + 1
            self._cond.notify_all()

    def wait_frame(self, seen: int, timeout: float = 5.0):
        """(newest frame, its number) once there is one newer than `seen`; (None, seen) at close."""
        with self._cond:
            self._cond.wait_for(lambda: self._closed or self._seq > seen, timeout)
            if self._closed or self._seq <= seen:
                return None, seen
            return self._jpeg, self._seq

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        self.httpd.shutdown()
        self.httpd.server_close()
