"""The command layer: every ``roboaux`` command, and everything that talks to a console.

It sits above the parts and is the only place that knows typer and rich: the parts below
(studies, runner, train, agent, losses, config, db, reports) never import it back.

- :mod:`~roboaux_lab.commands.app`: the root app (``--version``) and its groups;
- :mod:`~roboaux_lab.commands.train`: ``roboaux train``, one job as a one-arm study;
- :mod:`~roboaux_lab.commands.study`: ``roboaux study list|show|plan|run|status|prune``;
- :mod:`~roboaux_lab.commands.study_output`: what those print (rich tables and lines);
- :mod:`~roboaux_lab.commands.foreground`, :mod:`~roboaux_lab.commands.progress`: a study run with
  live progress bars (the runner reports through its ``RunEvents`` protocol);
- :mod:`~roboaux_lab.commands.db`: ``roboaux db info|migrate|export``;
- :mod:`~roboaux_lab.commands.report`: ``roboaux report ...``;
- :mod:`~roboaux_lab.commands.errors`: the lab's known errors as one red line and an exit code.

Nothing is imported here, so ``import roboaux_lab.commands.db`` loads no other command.
"""
