"""The values the evaluation's options take, importable without running anything.

Plain constants: the ``stepstone`` command line builds its parser from them; the
evaluation and its report import them from here.
"""

#: "on": the safety filter with the tube authority (its default); "predictive": with
#: predictive authority (:mod:`safety_filter.filter.predictive`); "family": the tube
#: authority over the gait family's backup (``FilterConfig(gaits="family")``); "off": no
#: filter.
FILTER_MODES = ("on", "off", "predictive", "family")
#: The reference configuration of the CLI's comparisons: (agent spec, filter label).
DEFAULT_REFERENCE = ("hzd-library", "on")
#: Stone families of a falsification campaign: name -> (scenario, difficulty).
FALSIFY_STONES = {"paper": ("paper", None), "paper-jitter": ("paper-jitter", None),
                  "easy": ("random", "easy"), "medium": ("random", "medium"),
                  "hard": ("random", "hard"), "wide": ("wide", None),
                  "wide-static": ("wide-static", None)}
#: The attackers of a default falsification campaign.
DEFAULT_ATTACKERS = ("random", "bang-bang", "swing-push", "negate", "sinusoid",
                     "ppo-residual-library", "hzd-library")
#: The gaits a walk of ``reproduce`` / ``sweep`` switches among: the shipped gait alone
#: (the paper's setup), the shipped gait library, or the gait family's members.
GAIT_SETS = ("single", "library", "family")
#: The walks whose step starts ``check-payloads`` checks: the gait library, the one-gait
#: controller, random torques through the safety filter.
PAYLOAD_SOURCES = ("library", "single-gait", "random-filtered")
