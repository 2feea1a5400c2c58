"""Only the package list is computed here; everything else is in pyproject.toml.

The Pi's payload (deploy/payload.sh) leaves out the workstation's packages (design/,
runtime/evaluation/, firmware_bridge/sitl/), and a wheel built from it must not list them.
"""

from pathlib import Path

from setuptools import setup

HERE = Path(__file__).resolve().parent
#: installed package -> folder (pyproject's package-dir maps the top-level ones).
PACKAGES = {
    "seadrone": "seadrone",
    "seadrone.design": "design",
    "seadrone.generated": "generated",
    "seadrone.runtime": "runtime",
    "seadrone.runtime.control": "runtime/control",
    "seadrone.runtime.service": "runtime/service",
    "seadrone.runtime.evaluation": "runtime/evaluation",
    "seadrone.firmware_bridge": "firmware_bridge",
    "seadrone.firmware_bridge.mavlink": "firmware_bridge/mavlink",
    "seadrone.firmware_bridge.sitl": "firmware_bridge/sitl",
    "seadrone.firmware_bridge.vessel": "firmware_bridge/vessel",
}

setup(packages=[p for p, folder in PACKAGES.items() if (HERE / folder / "__init__.py").is_file()])
