"""What the viewer's components share: the viser server, one lock, and how the page tells the
user what happened (the status line, notifications, the error state)."""

from __future__ import annotations

import threading

__all__ = ["Page"]


class Page:
    """The server, a re-entrant lock over the scene's state, the panel's title and status line,
    and the error shown to every client (also to one that connects later)."""

    def __init__(self, server):
        self.server = server
        self.lock = threading.RLock()
        self.error: str | None = None
        """The last error's message (None: the last action succeeded)."""
        server.gui.add_markdown("**gaussgrasp**: Gaussians of a single depth view, grasps by sweep")
        self.status_md = server.gui.add_markdown("loading ...")
        server.on_client_connect(self._on_connect)

    def _on_connect(self, client) -> None:
        if self.error is not None:
            client.add_notification("gaussgrasp", self.error, color="red", with_close_button=True)

    def status(self, text: str) -> None:
        """The panel's status line."""
        self.status_md.content = text

    def fail(self, message: str) -> None:
        """An error: the status line and a notification to every client say it."""
        self.error = message
        self.status(f"**Error:** {message}")
        self.notify_all("gaussgrasp", message, "red")

    def notify_all(self, title: str, body: str, color: str) -> None:
        for client in self.server.get_clients().values():
            client.add_notification(title, body, color=color, with_close_button=True)

    def loading(self, title: str, body: str) -> list:
        """A loading notification on every client (``remove()`` each when done)."""
        return [
            c.add_notification(title, body, loading=True, with_close_button=False)
            for c in self.server.get_clients().values()
        ]
