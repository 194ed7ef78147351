"""Which options of ``rip verify`` act in which mode: refused, or warned about as unused.

Judged here, where the flags are (docs/contract.md, rip verify): the verification engine
(:mod:`rip_cli.verify.engine`) runs what it is given and knows no flag. A mode's options that
it does not act on are refused before anything runs (exit 1, one message,
:func:`refuse_options`); an option that shapes a part of the command the other options do not
ask for is a warning (:func:`unused_options`).
"""

from __future__ import annotations

from rip_cli.core.errors import InputError

#: The modes of ``rip verify`` and the options given that they do not act on, with why
#: (docs/contract.md, rip verify): refused, exit 1, one message.
REFUSED = {
    "controller file": (
        (("x0_hanging", "inner_loop", "velocity_cutoff"),
         "the file describes the whole controller (its filter in 'velocity'); these options are for gains artefacts"),
        (("catch_time", "max_attempts"), "they check the swing-up from hanging (--x0 hanging), which a controller "
                                         "file has not"),
    ),
    "balance": (
        (("catch_time", "max_attempts"), "they check the swing-up from hanging; give --x0 hanging with gains from "
                                         "design --swing-up"),
    ),
    "hanging": (
        (("region", "region_max", "min_region"), "the region search is the balance loop's; the swing-up checks "
                                                 "its catch region instead"),
        (("inner_loop",), "the swing-up is designed and run on the plant alone, without an identified inner loop"),
    ),
}
FLAGS = {"x0_hanging": "--x0 hanging"}


def refuse_options(mode: str, given: set[str], where: str = "") -> None:
    """Refuse the options of ``rip verify`` given that ``mode`` does not act on (one InputError).

    Parameters
    ----------
    mode : "balance", "hanging" or "controller file" (a key of :data:`REFUSED`).
    given : names of the options given (``catch_time``, ``x0_hanging``, …).
    where : the file named in the message (the controller file).
    """
    for names, why in REFUSED[mode]:
        refused = [FLAGS.get(name, "--" + name.replace("_", "-")) for name in names if name in given]
        if not refused:
            continue
        if mode == "controller file":
            what = f"with a controller file ({where})"
        else:
            verb = "does" if len(refused) == 1 else "do"
            what = f"{verb} not apply {'to' if mode == 'hanging' else 'without'} --x0 hanging"
        raise InputError(f"{', '.join(refused)} {what}: {why}")


#: Options that shape a part of the command the other options do not ask for: given alone, the
#: run goes on and stderr says so (docs/contract.md, rip verify): option, what it needs, message.
UNUSED = (
    ("dask", "monte_carlo", "--dask runs the Monte Carlo plants; without --monte-carlo N it is ignored"),
    ("chunk_size", "monte_carlo", "--chunk-size cuts the Monte Carlo plants into chunks; without --monte-carlo N "
                                  "it is ignored"),
    ("min_success", "monte_carlo", "--min-success checks the Monte Carlo; without --monte-carlo N it is ignored"),
    ("region_max", "region", "--region-max bounds the region search; without --region or --min-region it is "
                             "ignored"),
)


def unused_options(given: set[str], monte_carlo: int, region: bool) -> list[str]:
    """The warnings for the options in ``given`` that shape nothing this command does (:data:`UNUSED`).

    ``--spread`` is :func:`rip_cli.verify.plants.plants_for`'s (its warning is in the result).
    """
    runs = {"monte_carlo": bool(monte_carlo), "region": bool(region)}
    return [message for name, needs, message in UNUSED if name in given and not runs[needs]]
