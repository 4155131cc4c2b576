"""The wire format: key space and payload schema shared by daemon and clients.

Both ``service`` and ``clients`` import this package; neither imports the other.
Documented in the README ("Key space", "Wire format").
"""

from .codec import (
    MAX_PUB_LENGTH,
    MAX_SEQ,
    VERSION,
    WireError,
    check_pub,
    check_rows,
    check_seq,
    decode,
    decode_error,
    decode_samples,
    encode,
    encode_error,
    encode_samples,
)
from .keys import (
    CHANNELS,
    DEFAULT_PREFIX,
    channel_key,
    check_name,
    daemon_key,
    split_channel_key,
)

__all__ = [
    "CHANNELS",
    "DEFAULT_PREFIX",
    "MAX_PUB_LENGTH",
    "MAX_SEQ",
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
    "decode_samples",
    "encode",
    "encode_error",
    "encode_samples",
    "split_channel_key",
]
