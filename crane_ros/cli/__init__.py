"""The ``crane-sil`` command line: launcher, interactive tools, bag and analysis tools.

The top layer: thin argument parsing over every package below it; nothing imports it.
"""
