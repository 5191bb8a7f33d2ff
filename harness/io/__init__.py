"""Files: atomic writes and sets, the EXR codec, the JSON convention, the exchange format for engines."""
