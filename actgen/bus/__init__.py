"""The bus: key expressions, message codec and schemas (no zenoh), and the zenoh session layer."""
