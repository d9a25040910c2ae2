"""One file per schema revision, named by its zero-padded number."""
