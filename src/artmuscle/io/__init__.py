"""Formats at the edges: log files (read, write, one header), the I/O module's word and
current codec, MJCF export."""
