"""Decoding whole topics into columns: bulk NumPy views for the analysis types, rosbags otherwise."""

from fieldkit.io.decode.topic import BULK_TYPES, DecodedTopic, DecodeError, decode_topic, decode_valid

__all__ = ["decode_topic", "decode_valid", "DecodedTopic", "DecodeError", "BULK_TYPES"]
