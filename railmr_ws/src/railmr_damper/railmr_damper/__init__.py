"""MR damper: modified Bouc-Wen model, identification, ANFIS inverse, force limiter, damper nodes.

ROS-free core (docs/damper.md):

* :mod:`.bouc_wen` -- eqs (19)-(23): ``BoucWenParams``, ``step``, ``simulate``, ``force_bounds``,
  ``current_for_force`` and ``MRDamperPair`` (the ``Actuator``);
* :mod:`.limiter` -- eq (38); :mod:`.velocity_estimator` -- piston velocity from accelerometers;
* :mod:`.anfis` (numpy) / :mod:`.anfis_train` (torch) / :mod:`.anfis_data` -- section 3.2;
* :mod:`.damper_controller` -- ``AnfisDamperController``, ``ExactInverseDamperController``,
  ``make_damper_controller``, ``make_damper_pair`` (the ``DamperController``);
* :mod:`.identification`, :mod:`.rig_data` -- eqs (24)-(26) and the rig CSV format;
* :mod:`.cli` -- ``railmr damper loops | rig-data | identify | train-anfis | estimator``.
"""
