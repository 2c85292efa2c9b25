"""The command-line programs, each a module with ``main(argv) -> exit code``.

``lazyrl COMMAND`` (:mod:`lazyrl.console`) and the thin ``scripts/*.py`` run them: ``train``
(:mod:`lazyrl.cli.train`), ``compare`` (:mod:`lazyrl.cli.compare_runs`), ``make-exploration``
(:mod:`lazyrl.cli.make_exploration`) and ``exact`` (:mod:`lazyrl.cli.exact_domains`). They are
part of the package, so an installed wheel has them. Bad input is one line on stderr
(``PROG: error: MESSAGE``, :class:`lazyrl.run.cli.ArgumentParser`) and exit code 2.
"""
