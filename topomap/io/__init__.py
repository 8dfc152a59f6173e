"""All file I/O: sequence readers, image/mask/depth decoding, the array-bundle store."""
