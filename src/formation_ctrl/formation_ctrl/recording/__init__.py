"""Recordings: bag writer, reader, repair, recorder and replayer nodes."""
