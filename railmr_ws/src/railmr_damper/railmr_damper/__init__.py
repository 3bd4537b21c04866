"""MR damper: modified Bouc-Wen model, identification, ANFIS inverse, force limiter, damper nodes."""
