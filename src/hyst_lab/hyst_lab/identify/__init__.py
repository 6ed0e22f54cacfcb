"""
Identification of the plant (hysteresis and arm) from recorded bags; no ROS.

``hyst identify`` (:mod:`~hyst_lab.identify.command`): :mod:`~hyst_lab.identify.data` reads the
samples and refuses bad input, :mod:`~hyst_lab.identify.hysteresis_fit`,
:mod:`~hyst_lab.identify.arm_fit` and :mod:`~hyst_lab.identify.joint_fit` are the output-error
fits (on :mod:`~hyst_lab.identify.fitting`, scipy's ``least_squares`` with the statistics of its
estimates, bounds from :mod:`~hyst_lab.identify.schema`), :mod:`~hyst_lab.identify.core` runs
them and the held-out validation, :mod:`~hyst_lab.identify.result` reports,
:mod:`~hyst_lab.identify.output` writes the parameter file, :mod:`~hyst_lab.identify.figure`
draws measured against simulated.
"""
