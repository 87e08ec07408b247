"""``hil commission``: commissioning one drive over SDO and PDO only, as on a real one.

    from gateway import commission
    commission.add_parser(subparsers)          # registers ``commission`` (argparse)
    exit_code = commission.run(args)

    from gateway.commission.session import CommissionOptions, commission
    result = commission("virtual:rig0", CommissionOptions(node=2, target_bandwidth=6.0))

Modules: ``session`` (the procedure, on the master), ``identify`` (what the node says it is), ``limits``
(from the robot description), ``plans`` (the step tests' set-points), ``trace`` (TPDO records),
``analysis`` (figures, frequency response, inertia), ``design`` (the two-mass tuning model), ``report``
(text, JSON, plots), ``command`` (argparse), ``errors``.
"""
from gateway.commission.command import add_parser, run

__all__ = ["add_parser", "run"]
