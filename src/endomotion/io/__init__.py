"""Input/output: video decode/encode, frame store, motion tables, atomic writes."""
