"""One channel's payloads in file order, kept zstd-compressed in blocks.

A flight log's JSON payloads are several times its (chunk-compressed) file; kept as
Python ``bytes`` objects they cost more again. Gathered per channel and compressed in
blocks of :data:`BLOCK_BYTES` (zstd level 1: one channel's JSON is repetitive, so it
compresses better than the file's interleaved chunks), a channel costs a fraction of its
share of the file, and reading it back is one decompression per block.
"""

from __future__ import annotations

from array import array
from collections.abc import Iterator

import zstandard

#: raw payload bytes gathered before a block is compressed
BLOCK_BYTES = 64 * 1024
#: zstd level: 1 is the fastest, and on JSON telemetry compresses as well as 3
LEVEL = 1


class PayloadStore:
    """Append payloads, then iterate them back (bytes) in the order they came.

    ``compressor``: a ``zstandard.ZstdCompressor`` the stores of one reader share (a
    compressor holds its own buffers; one per channel would cost more than the data).
    """

    __slots__ = ("_blocks", "_buf", "_ends", "_compressor", "count")

    def __init__(self, compressor: zstandard.ZstdCompressor | None = None) -> None:
        self._blocks: list[tuple[bytes, array]] = []   # (compressed block, end offsets)
        self._buf = bytearray()
        self._ends = array("I")
        self._compressor = compressor
        self.count = 0

    def append(self, data: bytes) -> None:
        self._buf += data
        self._ends.append(len(self._buf))
        self.count += 1
        if len(self._buf) >= BLOCK_BYTES:
            self._seal()

    def _seal(self) -> None:
        if not self._ends:
            return
        if self._compressor is None:
            self._compressor = zstandard.ZstdCompressor(level=LEVEL)
        # zstd hands back its output buffer at the compression bound: keep an exact copy
        block = bytes(memoryview(self._compressor.compress(self._buf)))
        self._blocks.append((block, self._ends))
        self._buf = bytearray()
        self._ends = array("I")

    def finish(self) -> None:
        """Compress what is pending and let go of the compressor (reading needs none)."""
        self._seal()
        self._compressor = None

    def __len__(self) -> int:
        return self.count

    @property
    def nbytes(self) -> int:
        """What the store holds: compressed blocks, offsets and pending raw bytes."""
        return (sum(len(b) + e.itemsize * len(e) for b, e in self._blocks)
                + len(self._buf) + self._ends.itemsize * len(self._ends))

    def __iter__(self) -> Iterator[bytes]:
        decompress = zstandard.ZstdDecompressor().decompress
        pending = [(bytes(self._buf), self._ends)] if self._ends else []
        for k, (block, ends) in enumerate(self._blocks + pending):
            raw = decompress(block) if k < len(self._blocks) else block
            start = 0
            for end in ends:
                yield raw[start:end]
                start = end
