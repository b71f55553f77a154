"""The ``nid`` command line: thin click commands that parse, call the library, report."""
