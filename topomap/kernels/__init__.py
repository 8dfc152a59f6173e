"""Numeric kernels shared by the pipeline stages and the localizers.

- :mod:`topomap.kernels.nn`: blocked Hamming / squared-L2 distances, nearest row, running
  first and second nearest neighbours, the nearest of each row's K candidate centres (a
  vocabulary tree's training and descent).
- :mod:`topomap.kernels.index`: exact (brute force) and inverted-file nearest-neighbour
  indexes over a fixed set of rows.
- :mod:`topomap.kernels.hnsw`: approximate k nearest neighbours of float rows (L1 or L2)
  through faiss's HNSW graph, seeded (the similarity graph over long runs of frames).
- :mod:`topomap.kernels.kmeans`: k-means (L2) / k-majority (Hamming) from k-means++ seeds,
  on one set of rows, on many small groups or on a few large ones, all through one Lloyd
  loop; cluster centres (means, bitwise majorities).
- :mod:`topomap.kernels.tree`: compiled (numba) loops of the vocabulary tree: the descent of
  binary descriptors, TF-IDF rows, posting-list sums (imported on first use).
- :mod:`topomap.kernels.inverted`: an inverted index of BoW rows, scoring a query against
  only the images that share its words.

Every kernel takes packed-bit ``uint8`` rows (binary descriptors) or float rows, is
deterministic given its ``numpy.random.Generator``, and breaks ties towards the lowest index.
"""
