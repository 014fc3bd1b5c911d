"""File I/O: reference EXRs (reading, writing, header validation), the reference cache, atomic writes."""
