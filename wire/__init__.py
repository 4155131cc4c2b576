"""The wire format: key space and payload schema shared by daemon and clients.

Both ``service`` and ``clients`` import this package; neither imports the other.
Documented in the README ("Key space", "Wire format").
"""

from .codec import VERSION, WireError, decode, decode_error, encode, encode_error
from .keys import (
    CHANNELS,
    DEFAULT_PREFIX,
    channel_key,
    check_name,
    daemon_key,
    split_channel_key,
)
from .samples import Samples, decode_samples, encode_samples, parse_samples

__all__ = [
    "CHANNELS",
    "DEFAULT_PREFIX",
    "Samples",
    "VERSION",
    "WireError",
    "channel_key",
    "check_name",
    "daemon_key",
    "decode",
    "decode_error",
    "decode_samples",
    "encode",
    "encode_error",
    "encode_samples",
    "parse_samples",
    "split_channel_key",
]
