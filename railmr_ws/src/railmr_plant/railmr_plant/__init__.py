"""17-DOF lateral railway vehicle model, track irregularities, exact discretisation, plant and sensor-delay nodes."""
