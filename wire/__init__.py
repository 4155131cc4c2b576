"""The wire format: key space and payload schema shared by daemon and clients.

Both ``service`` and ``clients`` import this package; neither imports the other.
Documented in the README ("Key space", "Wire format").
"""

from ._formats import (
    JSON_ENCODING,
    MSGPACK_ENCODING,
    encode_json,
    reply_format,
    selector_arguments,
)
from ._runs import parse_samples_run
from ._text import (
    MSGPACK_MAP_FIRST_BYTES,
    decode_csv_samples,
    decode_f64_samples,
    decode_json_samples,
    decode_text_samples,
    sniff,
    text_format,
)
from .codec import (
    VERSION,
    WireError,
    decode,
    decode_error,
    encode,
    encode_error,
    encode_map,
    map_entry,
    map_header,
)
from .keys import (
    CHANNELS,
    DEFAULT_PREFIX,
    channel_key,
    check_name,
    daemon_key,
    split_channel_key,
)
from .samples import (
    MAX_PUB_LENGTH,
    MAX_SEQ,
    Samples,
    check_pub,
    check_rows,
    check_seq,
    decode_samples,
    encode_samples,
    parse_samples,
)

__all__ = [
    "CHANNELS",
    "MAX_PUB_LENGTH",
    "MAX_SEQ",
    "JSON_ENCODING",
    "MSGPACK_ENCODING",
    "MSGPACK_MAP_FIRST_BYTES",
    "DEFAULT_PREFIX",
    "Samples",
    "VERSION",
    "WireError",
    "channel_key",
    "check_pub",
    "check_rows",
    "check_seq",
    "check_name",
    "daemon_key",
    "decode",
    "decode_error",
    "decode_csv_samples",
    "decode_f64_samples",
    "decode_json_samples",
    "decode_samples",
    "decode_text_samples",
    "encode",
    "encode_error",
    "encode_json",
    "encode_map",
    "encode_samples",
    "map_entry",
    "map_header",
    "parse_samples",
    "parse_samples_run",
    "reply_format",
    "selector_arguments",
    "sniff",
    "split_channel_key",
    "text_format",
]
