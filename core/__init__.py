"""Pure, deterministic computation for viewpoint control: no threads, clocks, sockets or serial ports."""
