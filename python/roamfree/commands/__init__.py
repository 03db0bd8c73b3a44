"""The ``calibrate`` and ``track`` commands (:mod:`~roamfree.commands.execute`): replaying a log
(:mod:`~roamfree.commands.run`), scoring the result (:mod:`~roamfree.commands.metrics`) and
writing the outputs (:mod:`~roamfree.commands.outputs`)."""
