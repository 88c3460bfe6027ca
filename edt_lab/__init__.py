"""edt_lab: running, training, evaluating and sweeping policies on edt-gym (above the environment layer)."""
