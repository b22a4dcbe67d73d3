"""Log files: the schema (t, Uy, Uz, y, z, Fy, Fz), one reader per file format, the time base, writers."""
