"""The ``crane-sil`` command line: launcher, interactive tools, bag and analysis tools."""
