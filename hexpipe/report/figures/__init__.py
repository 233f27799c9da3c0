"""Every figure of the study, registered: importing this package imports each section's module, in the
order the report shows its figures within a section, and so fills :data:`base.REGISTRY`.

One module per report section; the figures that run code (the CPG and environment, ``cpg``; the mapping,
reward and networks, ``model``; the robot's MuJoCo model, ``robot``) are apart from the ones drawn from a
study's tables:

============== ============================================================================================
module         figures
============== ============================================================================================
``cpg``        Hopf oscillator, gait transitions, joint filter, offset normalisation (simulated, no data)
``learning``   learning curves and test paths of cells and runs, Appendix B grids
``analysis``   reward histogram, main effects, R² by stage, scale search, residuals, interactions
``validation`` predictions, the validation ranking, reward against success
``robust``     IQM against the trimmed mean
``cost``       the cost Pareto front
``budget``     how effects and the answer move with training budget
``follow``     path following with the best agent
``model``      chapter-3 figures and tables of the controller and pipeline (mapping, reward, factors, networks,
               control loop, rule graph), computed from the code
``robot``      chapter-3 figures of the robot (parameters, normalisations, renders, ranges of motion), from its
               compiled MuJoCo model
``uncertainty`` bootstrap bands on learning curves, a performance profile
============== ============================================================================================

Adding a figure is one ``@figure``-decorated function in its section's module (:mod:`.base`); the stage
that draws them is :mod:`.draw` (``hexpipe figures``).
"""

import importlib

#: The section modules, imported in this order: registration order is the order of figures within a section.
MODULES = (
    "cpg",
    "learning",
    "analysis",
    "validation",
    "robust",
    "cost",
    "budget",
    "follow",
    "model",
    "robot",
    "uncertainty",
)

for _name in MODULES:
    importlib.import_module(f"{__name__}.{_name}")
