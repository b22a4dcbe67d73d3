"""Files the commands write and read: atomic writes, output paths and collisions, bounded JSON."""
