"""Topic contract, QoS, message packing, scenario schema, lockstep runtime and MCAP I/O shared by every imftc node."""
