"""railmr interface contract: topic names, QoS, frames, units, message converters, parameter-file loading."""
