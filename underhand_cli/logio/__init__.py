"""The MCAP log layer: every file underhand reads or writes goes through here.

Logs use message encoding ``json`` and schema encoding ``jsonschema``, with each schema
(``underhand_cli/schemas/<name>.json``) embedded in the file. Record times are integer
nanoseconds; message bodies carry ``timestamp`` as ``{"sec", "nsec"}``.

- :class:`LogWriter` writes a log atomically (all or nothing).
- :func:`read_log` reads any MCAP file into a :class:`LogFile`, salvaging one cut short.
- :func:`require_topic` checks a topic's schema and that it has messages.
- :func:`summarize` describes any MCAP file for ``underhand info``.
"""

from underhand_cli.logio._scan import SalvageInfo
from underhand_cli.logio.reader import ChannelInfo, LogFile, Message, read_log, require_topic
from underhand_cli.logio.schemas import load_schema, schema_names
from underhand_cli.logio.stamps import NS_PER_S, ns_to_stamp, stamp_to_ns
from underhand_cli.logio.summary import LogSummary, TopicSummary, summarize
from underhand_cli.logio.writer import DEFAULT_CHUNK_SIZE, METADATA_NAME, LogWriter

__all__ = [
    "DEFAULT_CHUNK_SIZE",
    "METADATA_NAME",
    "NS_PER_S",
    "ChannelInfo",
    "LogFile",
    "LogSummary",
    "LogWriter",
    "Message",
    "SalvageInfo",
    "TopicSummary",
    "load_schema",
    "ns_to_stamp",
    "read_log",
    "require_topic",
    "schema_names",
    "stamp_to_ns",
    "summarize",
]
