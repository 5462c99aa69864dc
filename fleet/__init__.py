"""What the covernet programs share: the fleet file, and (on the wire) key expressions,
message codecs, frame conversion and the MAVLink transport."""
