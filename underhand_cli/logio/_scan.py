"""One linear pass over the records of an MCAP file, shared by ``read_log`` and ``summarize``.

The pass uses :class:`mcap.stream_reader.StreamReader`, which reads every legal file (unlike
``mcap.reader.make_reader``, which needs a complete summary section). On top of it this
module decides what a damaged file is:

- **Cut short** (a recorder that crashed): the file has no footer and does not end with the
  MCAP magic. Every record before the cut is read and :class:`SalvageInfo` says where the
  cut is.
- **Corrupt**: a chunk fails its CRC or cannot be decompressed, the data section fails its
  CRC, or a record cannot be parsed although the file ends with the MCAP magic (so it was
  written whole and has been damaged since). This raises :class:`LogReadError`; nothing
  from such a file is trusted, because a damaged chunk in the middle would silently become
  a gap that looks like real data.
"""

from __future__ import annotations

import os
import stat
import struct
from collections.abc import Iterator
from pathlib import Path
from typing import IO, BinaryIO, NamedTuple, cast

from mcap.exceptions import EndOfFile, McapError, UnsupportedCompressionError
from mcap.records import Chunk, McapRecord, Message
from mcap.stream_reader import CRCValidationError, StreamReader, breakup_chunk

from underhand_cli.errors import LogReadError

__all__ = [
    "MAGIC",
    "CappedReader",
    "RecordScanner",
    "SalvageInfo",
    "check_input_file",
    "cut_short_error",
    "open_input",
]

#: The eight bytes that open and close every MCAP file.
MAGIC = b"\x89MCAP0\r\n"

# What the record parser raises on bytes that are not a well-formed record.
_PARSE_ERRORS = (McapError, struct.error, ValueError, KeyError, IndexError, OverflowError)


class SalvageInfo(NamedTuple):
    """How much of a file that was cut short could be read.

    Attributes:
        messages_recovered: Complete messages read before the cut.
        valid_bytes: Byte offset where the file breaks: every record before it was read
            whole; the record starting there (if any) is incomplete.
        file_size: Size of the file in bytes.
        reason: One sentence on what is missing.
    """

    messages_recovered: int
    valid_bytes: int
    file_size: int
    reason: str


def cut_short_error(path: Path, salvage: SalvageInfo) -> LogReadError:
    """The refusal of a file cut short, for readers called with ``strict=True``."""
    return LogReadError(
        f"the file was cut short: {salvage.reason}; "
        f"{salvage.messages_recovered} complete messages precede the cut",
        path,
    )


def check_input_file(path: Path) -> int:
    """Return the size of ``path`` in bytes after checking that it can be an MCAP file.

    Raises:
        LogReadError: The file is missing, a directory, not a regular file, or empty.
    """
    try:
        info = path.stat()
    except FileNotFoundError as err:
        raise LogReadError("file not found", path) from err
    except OSError as err:
        raise LogReadError(f"cannot read file: {err.strerror}", path) from err
    if stat.S_ISDIR(info.st_mode):
        raise LogReadError("is a directory, expected an MCAP file", path)
    if not stat.S_ISREG(info.st_mode):
        raise LogReadError("is not a regular file, expected an MCAP file", path)
    if info.st_size == 0:
        raise LogReadError("file is empty, expected an MCAP file", path)
    return info.st_size


def open_input(path: Path) -> BinaryIO:
    """Open ``path`` for reading in binary mode (never for writing).

    Raises:
        LogReadError: The file cannot be opened (e.g. permission denied).
    """
    try:
        return open(path, "rb")
    except OSError as err:
        raise LogReadError(f"cannot open file: {err.strerror}", path) from err


class CappedReader:
    """A read-only view of an open file whose ``read(n)`` asks for no more than is left.

    mcap's record parser calls ``read(length)`` with lengths taken from the file; a damaged
    length would otherwise make Python allocate that many bytes before finding the end of
    the file. Passed to mcap as an ``IO[bytes]`` (it has ``read``, ``seek``, ``tell`` and
    ``seekable``, which is all mcap uses).
    """

    def __init__(self, stream: BinaryIO, size: int) -> None:
        self._stream = stream
        self._size = size

    def read(self, n: int = -1) -> bytes:
        """Read up to ``n`` bytes (all that is left if ``n < 0``)."""
        left = max(0, self._size - self._stream.tell())
        return self._stream.read(left if n < 0 else min(n, left))

    def seek(self, offset: int, whence: int = os.SEEK_SET) -> int:
        """Move like :meth:`io.IOBase.seek`."""
        return self._stream.seek(offset, whence)

    def tell(self) -> int:
        """Return the position like :meth:`io.IOBase.tell`."""
        return self._stream.tell()

    def seekable(self) -> bool:
        """Return ``True``: MCAP inputs are regular files."""
        return True

    def as_io(self) -> IO[bytes]:
        """Return ``self`` typed as the file object mcap expects."""
        return cast(IO[bytes], self)


class RecordScanner:
    """Yield every record of an MCAP file in file order, the records inside chunks included.

    Chunks are unpacked here with their CRC checked; the ``Chunk`` records themselves are
    not yielded. After :meth:`records` is exhausted, :attr:`salvage` is ``None`` for a whole
    file and a :class:`SalvageInfo` for a file that was cut short.

    Args:
        path: The file's path, for error messages.
        stream: The open file, positioned anywhere; it is read from the start.
        file_size: Size of the file in bytes.
    """

    def __init__(self, path: Path, stream: BinaryIO, file_size: int) -> None:
        self.path = path
        self.salvage: SalvageInfo | None = None
        self.message_count = 0
        self._stream = stream
        self._file_size = file_size

    def records(self) -> Iterator[McapRecord]:
        """Yield the records; see the class docstring.

        Raises:
            LogReadError: The file is not MCAP, or is corrupt (see the module docstring).
        """
        self._stream.seek(0)
        if self._stream.read(len(MAGIC)) != MAGIC:
            raise LogReadError("not an MCAP file: it does not start with the MCAP magic", self.path)
        ends_whole = self._ends_with_magic()
        self._stream.seek(0)
        reader = StreamReader(
            CappedReader(self._stream, self._file_size).as_io(),
            validate_crcs=True,
            emit_chunks=True,
            # No record can be longer than the file: a larger length is damage, and
            # trusting it would allocate that much memory.
            record_size_limit=self._file_size,
        )
        records = iter(reader.records)
        good = len(MAGIC)  # end of the last record read whole
        while True:
            try:
                record = next(records)
            except StopIteration:
                return
            except CRCValidationError as err:  # the DataEnd record's data-section CRC
                raise LogReadError(
                    f"the data section fails its CRC check ({err}); the file is corrupt",
                    self.path,
                ) from err
            except _PARSE_ERRORS as err:
                self._broken(good, err, ends_whole)
                return
            except OSError as err:
                raise LogReadError(f"cannot read file: {err.strerror or err}", self.path) from err
            end = self._stream.tell()
            if isinstance(record, Chunk):
                yield from self._unpack(record, end)
            else:
                if isinstance(record, Message):
                    self.message_count += 1
                yield record
            good = end

    def _ends_with_magic(self) -> bool:
        if self._file_size < 2 * len(MAGIC):
            return False
        self._stream.seek(-len(MAGIC), os.SEEK_END)
        return self._stream.read(len(MAGIC)) == MAGIC

    def _unpack(self, chunk: Chunk, end: int) -> Iterator[McapRecord]:
        # Where the chunk record starts: opcode (1) + length (8) + the fixed fields
        # (8 + 8 + 8 + 4 + 4 + 8) + the compression name + the data. Padding, which no
        # writer uses, would make this smaller than the true start.
        start = end - (49 + len(chunk.compression.encode()) + len(chunk.data))
        try:
            inner = breakup_chunk(chunk, validate_crc=True)
        except CRCValidationError as err:
            raise LogReadError(
                f"the chunk at byte {start} fails its CRC check (stored {err.expected:#010x}, "
                f"computed {err.actual:#010x}); the file is corrupt",
                self.path,
            ) from err
        except UnsupportedCompressionError as err:
            raise LogReadError(
                f"the chunk at byte {start} uses compression {chunk.compression!r}, "
                "which this reader does not support",
                self.path,
            ) from err
        except Exception as err:  # zstandard, lz4 and the record parser raise their own types
            raise LogReadError(
                f"the chunk at byte {start} cannot be decompressed or parsed "
                f"({type(err).__name__}: {err}); the file is corrupt",
                self.path,
            ) from err
        for record in inner:
            if isinstance(record, Message):
                self.message_count += 1
            yield record

    def _broken(self, good: int, err: Exception, ends_whole: bool) -> None:
        detail = "unexpected end of file" if isinstance(err, EndOfFile) else f"{err}"
        if ends_whole:
            raise LogReadError(
                f"the record at byte {good} cannot be read ({detail}), yet the file ends "
                "with the MCAP magic as a whole file does; the file is corrupt",
                self.path,
            ) from err
        if good >= self._file_size:
            reason = f"the file stops after the record ending at byte {good}, with no footer"
        else:
            reason = (
                f"the file stops {self._file_size - good} bytes into the record at byte "
                f"{good}, with no footer"
            )
        self.salvage = SalvageInfo(
            messages_recovered=self.message_count,
            valid_bytes=good,
            file_size=self._file_size,
            reason=reason,
        )
