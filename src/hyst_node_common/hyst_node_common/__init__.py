"""What every hyst node shares: parameters, runtime, topic names and QoS."""
