"""Files the commands write and read: atomic writes, output paths and collisions, bounded JSON (and the
one rule for the JSON the tool writes: non-finite numbers as null)."""
