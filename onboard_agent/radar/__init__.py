"""Radar boards, chirp profiles, TI .cfg files, raw decoding, DCA1000 I/O and capture folders."""
