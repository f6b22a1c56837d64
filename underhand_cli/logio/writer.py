"""Writing underhand's MCAP logs: JSON messages, JSON-schema schemas, all or nothing.

A log is written to a hidden temporary file beside the output and renamed into place only
when the ``with`` block ends without an exception, so a crash, an error or Ctrl-C never
leaves a partial file under the output name::

    with LogWriter(out, metadata={"command": "estimate"}, inputs=[session]) as log:
        for t_ns, q in configurations:
            log.write("/hand/configuration", "underhand.HandConfiguration", t_ns,
                      {"timestamp": ns_to_stamp(t_ns), "joint_names": names, "positions": q})

Files use message encoding ``json`` and schema encoding ``jsonschema``; each schema is
embedded in the file, so Foxglove and :func:`underhand_cli.logio.read_log` can check the
messages without underhand installed. Record times are integer nanoseconds.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import secrets
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any, BinaryIO

from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

from underhand_cli import __version__
from underhand_cli.atomic import check_output_path
from underhand_cli.errors import LogWriteError
from underhand_cli.logio.schemas import schema_bytes

__all__ = ["DEFAULT_CHUNK_SIZE", "LIBRARY", "METADATA_NAME", "LogWriter"]

#: Name of the metadata record every underhand log carries.
METADATA_NAME = "underhand"
#: Uncompressed bytes per chunk. A file cut short loses at most the chunk being written.
DEFAULT_CHUNK_SIZE = 1024 * 1024
#: The ``library`` string written into the MCAP header.
LIBRARY = f"underhand/{__version__}; {LIBRARY_IDENTIFIER}"

_MAX_TIME_NS = 2**64 - 1


class LogWriter:
    """Write an MCAP log atomically; use it as a context manager.

    Args:
        path: The output file. Nothing appears there until the ``with`` block exits
            without an exception.
        metadata: Written as the metadata record named ``"underhand"`` (str to str), e.g.
            the command line and the versions that produced the log.
        force: Overwrite ``path`` if it exists.
        inputs: The files the log is computed from; ``path`` may not be one of them.
        chunk_size: Uncompressed bytes per chunk (zstd-compressed, CRC-checked).

    Raises:
        LogWriteError: ``path`` is one of ``inputs``, exists (without ``force``) or is a
            directory, its directory is missing or not writable, or ``metadata`` is not a
            map of strings to strings.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        metadata: Mapping[str, str],
        force: bool = False,
        inputs: Sequence[str | os.PathLike[str]] = (),
        chunk_size: int = DEFAULT_CHUNK_SIZE,
    ) -> None:
        self.path = Path(path)
        self._target = self.path.resolve()
        self._force = force
        self._chunk_size = chunk_size
        self._metadata = _check_string_map(self.path, METADATA_NAME, metadata)
        self._check_output([Path(p) for p in inputs])
        self._tmp: Path | None = None
        self._file: BinaryIO | None = None
        self._mcap: Writer | None = None
        self._schema_ids: dict[str, int] = {}
        self._channels: dict[str, tuple[int, str]] = {}  # topic -> (channel id, schema name)
        self._sequence: dict[int, int] = {}
        self._metadata_names = {METADATA_NAME}
        self.message_count = 0

    def _check_output(self, inputs: list[Path]) -> None:
        check_output_path(self.path, inputs, force=self._force)

    def __enter__(self) -> LogWriter:
        if self._file is not None or self._tmp is not None:
            raise RuntimeError("a LogWriter can be entered only once")
        self._file = self._create_temporary()
        try:
            self._mcap = Writer(
                self._file,
                chunk_size=self._chunk_size,
                compression=CompressionType.ZSTD,
                enable_crcs=True,
                enable_data_crcs=True,
            )
            self._mcap.start(profile="", library=LIBRARY)
            self._mcap.add_metadata(METADATA_NAME, self._metadata)
        except BaseException:
            self._discard()
            raise
        return self

    def _create_temporary(self) -> BinaryIO:
        folder = self._target.parent
        for _ in range(100):
            tmp = folder / f".{self._target.name}.{secrets.token_hex(4)}.tmp"
            try:
                # 0o666 less the umask: the final file gets the usual permissions.
                fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
            except FileExistsError:
                continue
            except OSError as err:
                raise LogWriteError(
                    f"cannot create a file in {folder}: {err.strerror}", self.path
                ) from err
            self._tmp = tmp
            return os.fdopen(fd, "wb")
        raise LogWriteError(f"cannot create a temporary file in {folder}", self.path)

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        if exc_type is not None:
            self._discard()
            return
        try:
            self._commit()
        except OSError as err:
            self._discard()
            raise LogWriteError(f"cannot write the log: {err.strerror or err}", self.path) from err
        except BaseException:
            self._discard()
            raise

    def _commit(self) -> None:
        if self._mcap is None or self._file is None or self._tmp is None:
            raise RuntimeError("LogWriter.__exit__ without __enter__")
        self._mcap.finish()
        self._file.flush()
        os.fsync(self._file.fileno())
        self._file.close()
        if self._target.exists() and not self._force:
            raise LogWriteError("appeared while the log was written; not overwritten", self.path)
        os.replace(self._tmp, self._target)
        self._tmp = None
        self._mcap = None
        _fsync_directory(self._target.parent)

    def _discard(self) -> None:
        """Close and delete the temporary file; never raises."""
        if self._file is not None and not self._file.closed:
            with contextlib.suppress(OSError):  # the file is deleted next
                self._file.close()
        if self._tmp is not None:
            self._tmp.unlink(missing_ok=True)
            self._tmp = None
        self._mcap = None

    def write(
        self, topic: str, schema_name: str, log_time_ns: int, message: Mapping[str, Any]
    ) -> None:
        """Append one message; publish time is set equal to the log time.

        The first message on a topic registers its channel, and the first use of a schema
        embeds it in the file. A topic keeps the schema of its first message.

        Args:
            topic: Channel topic, e.g. ``"/pom/pose"``.
            schema_name: A name from :func:`underhand_cli.logio.schema_names`.
            log_time_ns: Log time, integer nanoseconds, ``0 <= t < 2**64``.
            message: The message body; it should validate against the schema. Numpy arrays
                and scalars are converted with ``tolist()``.

        Raises:
            LogWriteError: The time is out of range, the topic already has another schema,
                or the message holds NaN, an infinity, or a value JSON cannot encode.
            LogSchemaError: ``schema_name`` is not a known schema.
        """
        mcap = self._open_writer()
        if isinstance(log_time_ns, bool) or not isinstance(log_time_ns, int):
            raise LogWriteError(
                f"topic {topic}: log time must be integer nanoseconds, got {log_time_ns!r}",
                self.path,
            )
        if not 0 <= log_time_ns <= _MAX_TIME_NS:
            raise LogWriteError(
                f"topic {topic}: log time must be in [0, 2**64) ns, got {log_time_ns}", self.path
            )
        channel_id = self._channel(mcap, topic, schema_name)
        data = _encode(self.path, topic, message)
        sequence = self._sequence[channel_id]
        self._sequence[channel_id] = sequence + 1
        mcap.add_message(
            channel_id=channel_id,
            log_time=log_time_ns,
            data=data,
            publish_time=log_time_ns,
            sequence=sequence,
        )
        self.message_count += 1

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Add a metadata record ``name`` (str to str) besides the ``"underhand"`` one.

        Raises:
            LogWriteError: ``name`` is empty or already used, or ``data`` is not a map of
                strings to strings.
        """
        mcap = self._open_writer()
        if not isinstance(name, str) or not name:
            raise LogWriteError(
                f"metadata name must be a non-empty string, got {name!r}", self.path
            )
        if name in self._metadata_names:
            raise LogWriteError(f"metadata record {name!r} is already written", self.path)
        checked = _check_string_map(self.path, name, data)
        mcap.add_metadata(name, checked)
        self._metadata_names.add(name)

    def _open_writer(self) -> Writer:
        if self._mcap is None:
            raise RuntimeError("LogWriter.write() outside its with-block")
        return self._mcap

    def _channel(self, mcap: Writer, topic: str, schema_name: str) -> int:
        known = self._channels.get(topic)
        if known is not None:
            channel_id, known_schema = known
            if known_schema != schema_name:
                raise LogWriteError(
                    f"topic {topic} already has schema {known_schema}, cannot write {schema_name}",
                    self.path,
                )
            return channel_id
        if not isinstance(topic, str) or not topic:
            raise LogWriteError(f"topic must be a non-empty string, got {topic!r}", self.path)
        schema_id = self._schema_ids.get(schema_name)
        if schema_id is None:
            schema_id = mcap.register_schema(
                name=schema_name, encoding=SchemaEncoding.JSONSchema, data=schema_bytes(schema_name)
            )
            self._schema_ids[schema_name] = schema_id
        channel_id = mcap.register_channel(
            topic=topic, message_encoding=MessageEncoding.JSON, schema_id=schema_id
        )
        self._channels[topic] = (channel_id, schema_name)
        self._sequence[channel_id] = 0
        return channel_id


def _check_string_map(path: Path, name: str, data: Mapping[str, str]) -> dict[str, str]:
    if not isinstance(data, Mapping):
        raise LogWriteError(f"metadata {name!r} must be a mapping, got {type(data).__name__}", path)
    for key, value in data.items():
        if not isinstance(key, str) or not isinstance(value, str):
            raise LogWriteError(
                f"metadata {name!r} must map str to str; {key!r}: {value!r} does not", path
            )
    return dict(data)


def _to_builtin(value: object) -> Any:
    """``json.dumps`` hook: numpy arrays and scalars become lists and Python numbers."""
    tolist = getattr(value, "tolist", None)
    if callable(tolist):
        return tolist()
    raise TypeError(f"Object of type {type(value).__name__} is not JSON serializable")


def _encode(path: Path, topic: str, message: Mapping[str, Any]) -> bytes:
    if not isinstance(message, Mapping):
        raise LogWriteError(
            f"topic {topic}: a message must be a mapping, got {type(message).__name__}", path
        )
    try:
        text = json.dumps(
            message,
            allow_nan=False,
            ensure_ascii=False,
            separators=(",", ":"),
            default=_to_builtin,
        )
    except (ValueError, TypeError) as err:
        raise LogWriteError(f"topic {topic}: {_describe_unencodable(message, err)}", path) from err
    return text.encode("utf-8")


def _describe_unencodable(message: Mapping[str, Any], err: Exception) -> str:
    found = _find_unencodable(message, "")
    if found is None:
        return f"the message cannot be encoded as JSON ({err})"
    field, value = found
    if isinstance(value, float):
        return f"field {field} is {value}; JSON has no NaN or infinity"
    return f"field {field} has type {type(value).__name__}, which JSON cannot encode"


def _find_unencodable(value: object, field: str) -> tuple[str, object] | None:
    """Return the first ``(field path, value)`` in ``value`` that JSON cannot encode."""
    if isinstance(value, Mapping):
        for key, item in value.items():
            if not isinstance(key, (str, int, float, bool)) and key is not None:
                return (f"{field}.{key!r}" if field else repr(key)), key
            found = _find_unencodable(item, f"{field}.{key}" if field else str(key))
            if found is not None:
                return found
        return None
    if isinstance(value, (list, tuple)):
        for index, item in enumerate(value):
            found = _find_unencodable(item, f"{field}[{index}]")
            if found is not None:
                return found
        return None
    if isinstance(value, float):
        return None if math.isfinite(value) else (field, value)
    if value is None or isinstance(value, (str, int, bool)):
        return None
    tolist = getattr(value, "tolist", None)
    if callable(tolist):
        return _find_unencodable(tolist(), field)
    return field, value


def _fsync_directory(folder: Path) -> None:
    """Make the rename durable where the platform allows it; best effort."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        with contextlib.suppress(OSError):  # some file systems cannot fsync a directory
            os.fsync(fd)
    finally:
        os.close(fd)
