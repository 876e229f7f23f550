"""A local HTTP server (``http.server``, 127.0.0.1) for the viewer page and the files it shows.

``/viewer/...`` serves the static page (:data:`reachgrasp.viewer.STATIC_DIR`), ``/files/<name>`` the given files
(paths or bytes). :meth:`ViewerServer.page_url` builds the page's URL with its query parameters. Used by
``reachgrasp view`` and the browser test; the HTTP service serves the same static files itself.
"""

from __future__ import annotations

import mimetypes
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any, Mapping
from urllib.parse import quote, unquote, urlencode, urlsplit

from reachgrasp.viewer import STATIC_DIR

__all__ = ["ViewerServer", "CONTENT_TYPES"]

CONTENT_TYPES = {
    ".html": "text/html; charset=utf-8",
    ".js": "text/javascript; charset=utf-8",
    ".json": "application/json",
    ".glb": "model/gltf-binary",
    ".png": "image/png",
    ".txt": "text/plain; charset=utf-8",
}


class ViewerServer:
    """Serve the viewer and ``files`` ({name: path or bytes}) on ``host:port`` (0 = a free port) in a thread.

    Use as a context manager, or :meth:`start` / :meth:`stop`.
    """

    def __init__(self, files: Mapping[str, Path | str | bytes] | None = None, host: str = "127.0.0.1", port: int = 0) -> None:
        self.files: dict[str, Path | bytes] = {}
        for name, v in (files or {}).items():
            self.add(name, v)
        self._httpd = ThreadingHTTPServer((host, port), self._handler())
        self._thread: threading.Thread | None = None

    def add(self, name: str, content: Path | str | bytes) -> str:
        """Serve ``content`` at ``/files/<name>``; returns that path."""
        if not name or "/" in name or name.startswith("."):
            raise ValueError(f"file name must be a plain name, got {name!r}")
        self.files[name] = content if isinstance(content, bytes) else Path(content)
        return f"/files/{quote(name)}"

    @property
    def base_url(self) -> str:
        host, port = self._httpd.server_address[:2]
        name = host.decode() if isinstance(host, bytes) else str(host)
        return f"http://{name}:{port}"

    def page_url(self, **params: Any) -> str:
        """URL of the page with query parameters (e.g. ``glb="/files/scene.glb"``; None values are left out)."""
        q = urlencode({k: v for k, v in params.items() if v is not None}, safe="/,")
        return f"{self.base_url}/viewer/index.html" + (f"?{q}" if q else "")

    def start(self) -> "ViewerServer":
        self._thread = threading.Thread(target=self._httpd.serve_forever, name="reachgrasp-viewer", daemon=True)
        self._thread.start()
        return self

    def serve_forever(self) -> None:
        """Serve in this thread until interrupted; then :meth:`close`."""
        self._httpd.serve_forever()

    def close(self) -> None:
        """Release the socket (after :meth:`serve_forever`)."""
        self._httpd.server_close()

    def stop(self) -> None:
        self._httpd.shutdown()
        self._httpd.server_close()
        if self._thread is not None:
            self._thread.join(timeout=5)

    def __enter__(self) -> "ViewerServer":
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.stop()

    def _handler(self) -> type[BaseHTTPRequestHandler]:
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, format: str, *args: Any) -> None:  # quiet
                pass

            def do_GET(self) -> None:
                path = unquote(urlsplit(self.path).path)
                body: bytes | None = None
                name = ""
                if path.startswith("/viewer/"):
                    rel = path[len("/viewer/"):] or "index.html"
                    p = (STATIC_DIR / rel).resolve()
                    if p.is_file() and STATIC_DIR in p.parents and p.suffix != ".py":
                        body, name = p.read_bytes(), p.name
                elif path.startswith("/files/"):
                    name = path[len("/files/"):]
                    v = server.files.get(name)
                    if isinstance(v, bytes):
                        body = v
                    elif isinstance(v, Path) and v.is_file():
                        body = v.read_bytes()
                if body is None:
                    self.send_error(404, "not found")
                    return
                ext = Path(name).suffix.lower()
                ctype = CONTENT_TYPES.get(ext) or mimetypes.guess_type(name)[0] or "application/octet-stream"
                self.send_response(200)
                self.send_header("Content-Type", ctype)
                self.send_header("Content-Length", str(len(body)))
                self.send_header("Cache-Control", "no-store")
                self.end_headers()
                self.wfile.write(body)

        return Handler
