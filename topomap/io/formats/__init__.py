"""One module per sequence format; each defines its reader (``READER``).

The built-in readers are registered in :mod:`topomap.plugins`;
:func:`topomap.io.sequences.read_sequence` picks one by name or by looking at the path.
"""
