"""The MCAP log layer: every file underhand reads or writes goes through here.

Logs use message encoding ``json`` and schema encoding ``jsonschema``, with each schema
(``underhand_cli/schemas/<name>.json``) embedded in the file. Record times are integer
nanoseconds; message bodies carry ``timestamp`` as ``{"sec", "nsec"}``.

- :class:`LogWriter` writes a log atomically (all or nothing).
- :func:`read_log` reads any MCAP file into a :class:`LogFile`, salvaging one cut short.
- :func:`require_topic` checks a topic's schema and that it has messages.
- :func:`summarize` describes any MCAP file for ``underhand info``.
- :class:`Session` (:mod:`~underhand_cli.logio.session`): motor states paired with POM
  observations, and the ``underhand`` metadata record (:func:`make_metadata`).
- :mod:`~underhand_cli.logio.messages`: builders and parsers of the schema's messages.

It uses only the foundations (errors, se3, atomic); every other subpackage builds on it.
"""

from underhand_cli.logio._scan import SalvageInfo
from underhand_cli.logio.reader import ChannelInfo, LogFile, Message, read_log, require_topic
from underhand_cli.logio.schemas import load_schema, schema_names
from underhand_cli.logio.session import (
    SETTLE_NS,
    START_NS,
    STEP_NS,
    Session,
    load_session,
    make_metadata,
    session_from_log,
)
from underhand_cli.logio.stamps import NS_PER_S, ns_to_stamp, stamp_to_ns
from underhand_cli.logio.summary import LogSummary, TopicSummary, summarize
from underhand_cli.logio.writer import DEFAULT_CHUNK_SIZE, METADATA_NAME, LogWriter

__all__ = [
    "DEFAULT_CHUNK_SIZE",
    "METADATA_NAME",
    "NS_PER_S",
    "SETTLE_NS",
    "START_NS",
    "STEP_NS",
    "ChannelInfo",
    "LogFile",
    "LogSummary",
    "LogWriter",
    "Message",
    "SalvageInfo",
    "Session",
    "TopicSummary",
    "load_schema",
    "load_session",
    "make_metadata",
    "ns_to_stamp",
    "read_log",
    "require_topic",
    "schema_names",
    "session_from_log",
    "stamp_to_ns",
    "summarize",
]
