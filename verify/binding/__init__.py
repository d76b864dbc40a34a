"""The C binding: the cffi build, the bit-exact twin and its comparison, number codecs, the isolated child process."""
