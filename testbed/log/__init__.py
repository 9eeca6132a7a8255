"""The MCAP log: the writer (in-process or a process of its own), the reader, and what a log tells: records, reports, measurements."""
