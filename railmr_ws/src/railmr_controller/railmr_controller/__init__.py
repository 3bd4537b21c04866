"""H-infinity system controller (yaw + rolling pendulum) and baseline controllers, system-controller node."""
