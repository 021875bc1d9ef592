"""The SINS-R1 wire contract (ICD), as pure codecs shared by the drivers and the virtual block:
the object dictionary and its value encoding, abort codes, CRCs, UART framing, sample batches.
Nothing here opens a port or a socket."""
