"""
An example control method from outside the project: ``pd_gravity`` (docs/extending.md).

The method, its registry record and its law are one module, :mod:`hyst_pd_gravity.pd_gravity`;
the entry point ``pd_gravity`` of the group ``hyst.methods`` (pyproject.toml) names its record.
"""

# adaptive_ctrl.laws imports every registered law as it loads, this package's too: importing
# it first lets `import hyst_pd_gravity.pd_gravity` work before anything else has imported it.
import adaptive_ctrl.laws  # noqa: F401
