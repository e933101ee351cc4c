"""Watching the workcell: a rerun logger of the controller's events and a dataset viewer.

``viewer.rerun_logger.RerunLogger`` implements ``controller.observe.ControllerObserver`` on the
rerun SDK (an optional extra: ``pip install calibrationless[viewer]``); tools attach it with
``--viewer`` (spawn a viewer) or ``--rrd FILE`` (record). The controller never imports this package.
"""
