"""Hardware-in-the-loop tests: drivers against fake devices on real ptys and sockets."""
