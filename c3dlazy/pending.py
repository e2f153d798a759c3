"""The frame bytes a fed input holds until they make a chunk (:class:`PendingBytes`).

The pieces are copied in with numpy, which releases the GIL for the copy: a service
parsing an upload on a worker thread leaves its event loop free meanwhile (with a
``bytearray`` the copy, about a third of the parse's own work, held the GIL). A chunk
is handed out as an array over the buffer, never copied again; the buffer is never
written where a handed-out chunk lies (a new one is made instead), so a chunk stays as
it was handed out.
"""

from __future__ import annotations

import numpy as np

__all__ = ["PendingBytes"]

#: the smallest buffer made
_FIRST = 64 * 1024


class PendingBytes:
    """A queue of bytes: :meth:`extend` at the end, :meth:`take` from the front.

    ``reserve``: the bytes a chunk usually takes. A new buffer is sized for that once
    at least as many bytes have arrived (a small input never reserves more than twice
    what it holds); before, and for more than that, it grows by doubling.
    """

    __slots__ = ("_buf", "_len", "_reserve", "_seen", "_start")

    def __init__(self, reserve: int = 0) -> None:
        self._buf = np.empty(0, np.uint8)
        self._start = 0          # the first byte still held
        self._len = 0            # bytes held
        self._reserve = max(0, int(reserve))
        self._seen = 0           # bytes ever extended

    def __len__(self) -> int:
        return self._len

    def __repr__(self) -> str:
        return f"<PendingBytes {self._len} bytes held, buffer {self._buf.size}>"

    def extend(self, data: bytes | bytearray | memoryview) -> None:
        """Add ``data`` (copied) at the end."""
        n = len(data)
        if not n:
            return
        self._seen += n
        end = self._start + self._len
        if end + n > self._buf.size:
            self._grow(n)
            end = self._len
        self._buf[end:end + n] = np.frombuffer(data, np.uint8)
        self._len += n

    def take(self, n: int) -> np.ndarray:
        """The first ``n`` bytes (``n`` at most those held), no longer held."""
        if not 0 <= n <= self._len:
            raise ValueError(f"take({n}) of {self._len} bytes held")
        out = self._buf[self._start:self._start + n]
        self._start += n
        self._len -= n
        return out

    def head(self, n: int) -> bytes:
        """A copy of the first ``n`` bytes (they stay held)."""
        return bytes(self._buf[self._start:self._start + min(n, self._len)])

    def view(self) -> memoryview:
        """The bytes held, as a memoryview (valid until the next :meth:`extend`)."""
        return self._buf[self._start:self._start + self._len].data

    def truncate(self, n: int) -> None:
        """Keep the first ``n`` bytes only."""
        self._len = max(0, min(self._len, n))

    def _grow(self, n: int) -> None:
        """A new buffer with the bytes held at its start and room for ``n`` more (the old
        one may lie under a handed-out chunk: it is not written again)."""
        need = self._len + n
        if self._seen >= self._reserve >= need:     # as many have arrived: room for a chunk
            size = self._reserve
        else:
            size = max(_FIRST, 2 * need)
        buf = np.empty(size, np.uint8)
        buf[:self._len] = self._buf[self._start:self._start + self._len]
        self._buf, self._start = buf, 0
