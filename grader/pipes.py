"""Reading a child's output without letting it fill the grader's memory."""
from __future__ import annotations

import threading


class CappedReader:
    """Reads a pipe to its end in a thread, keeping its first `head` and last `tail` bytes."""

    def __init__(self, pipe, head: int, tail: int = 0):
        self.first, self.last, self.dropped = bytearray(), bytearray(), 0
        self.head, self.tail = head, tail
        self.thread = threading.Thread(target=self._run, args=(pipe,), daemon=True)
        self.thread.start()

    def _run(self, pipe):
        for chunk in iter(lambda: pipe.read(65536), b""):
            room = max(self.head - len(self.first), 0)
            self.first += chunk[:room]
            rest = chunk[room:]
            if self.tail:
                self.last += rest
                if len(self.last) > self.tail:
                    self.dropped += len(self.last) - self.tail
                    del self.last[:-self.tail]
            else:
                self.dropped += len(rest)

    def text(self) -> str:
        self.thread.join(timeout=5)
        if not self.dropped:
            return (self.first + self.last).decode("utf-8", "replace")
        if self.tail:
            middle = f"\n[... {self.dropped} bytes of output left out ...]\n".encode()
            return (self.first + middle + self.last).decode("utf-8", "replace")
        return self.first.decode("utf-8", "replace") + f"\n[... {self.dropped} more bytes of output left out ...]"
