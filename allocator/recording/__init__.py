"""MCAP recordings: writer, reader, live recorder, replay."""
