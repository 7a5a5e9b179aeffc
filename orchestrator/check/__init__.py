"""``unicycle-cosim check``: FMI 2.0 compliance checks on any FMU, as a matrix of checks by FMU.

A product of its own inside the orchestrator.  Its modules import one way: ``compliance`` imports ``hosts`` and
``report``, which import ``outcome``, which imports nothing of the package; ``runs`` runs alone in its child:

``outcome``
    what a check ends with (``Outcome``: pass, FAIL or skip with its lines) and the ``Report`` of one FMU;
``compliance``
    the checks of one FMU and of a list of FMUs (``check_fmus``, ``check_matrix``, ``check_fmu``), its module
    docstring listing them;
``runs``
    the run checks in fmpy, in a child process (``python -m orchestrator.check.runs``);
``hosts``
    the FMU in a C host (``check_host.c``, built on the host helper ``fmi_host.c`` / ``fmi_host.h`` that the C
    hosts of the tests and benchmarks share) and in libcosim;
``report``
    the matrix as a text table and as JUnit XML.

Exit status of ``unicycle-cosim check`` (``orchestrator.cli``), one meaning per number:

0    every FMU passed every check;
1    one or more FMUs have problems (``EXIT_PROBLEMS``); how many is the last line on stderr ("2 of 3 FMU(s)
     with problems"), which ones and why the lines on stdout, the matrix and the JUnit file;
2    the user's input, refused before any check: a bad argument, or a JUnit file that may not be written (the
     exit status of every user error of every command);
125  the checks ran and their results were printed, but the file system refused to write the JUnit file (a full
     disk; ``EXIT_REPORT_UNWRITTEN``, as ``env`` and ``timeout`` give 125 when they themselves fail);
130, 143  stopped by SIGINT (Ctrl-C) or SIGTERM (128 + the signal).

Why not the number of FMUs with problems, as before: 2 is every command's usage error, so a count would either
mean two things at 2 or have to skip it; the count is printed instead.  This module imports nothing, so that
the command line reads these numbers without loading the checks.
"""

#: ``check``: one or more FMUs have problems (their number is printed on stderr)
EXIT_PROBLEMS = 1
#: ``check``: the checks ran but the JUnit file could not be written (a full disk)
EXIT_REPORT_UNWRITTEN = 125
