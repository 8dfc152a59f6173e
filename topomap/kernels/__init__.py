"""Numeric kernels shared by the pipeline stages and the localizers.

- :mod:`topomap.kernels.nn`: blocked Hamming / squared-L2 distances, nearest row, running
  first and second nearest neighbours.
- :mod:`topomap.kernels.index`: exact (brute force) and inverted-file nearest-neighbour
  indexes over a fixed set of rows.
- :mod:`topomap.kernels.kmeans`: k-means (L2) / k-majority (Hamming) from k-means++ seeds,
  on one set of rows or on many groups at once; cluster centres (means, bitwise majorities).

Every kernel takes packed-bit ``uint8`` rows (binary descriptors) or float rows, is
deterministic given its ``numpy.random.Generator``, and breaks ties towards the lowest index.
"""
