"""The published CBF cases, each with its design model, its safety filter and the nominal controller it filters.

* :mod:`~testbed.filters.cases.acc`: adaptive cruise control, the classic CLF-CBF-QP benchmark (Ames et al.);
* :mod:`~testbed.filters.cases.missile`: the missile angle-of-attack HOCBF (Autenrieb, Fisher, Annaswamy);
* :mod:`~testbed.filters.cases.cooperative_missiles`: decentralised separation filters of two missiles;
* :mod:`~testbed.filters.cases.helicopter`: bounding-box constraints by several robust CBFs at once;
* :mod:`~testbed.filters.cases.manipulators`: energy-based and exponential CBFs on robot arms (Maiani et al.);
* :mod:`~testbed.filters.cases.merging`: traffic merging under the OCBF controller (Xiao, Cassandras, Belta);
* :mod:`~testbed.filters.cases.mobile_robot`: the survey's point robot driven to a goal.

Their plants are in :mod:`testbed.models` (FMUs built from the same equations), their campaign block kinds in
:mod:`testbed.campaign.blocks`, their campaigns in ``campaigns/``.  The cases of the other filter families live in
their family: :mod:`testbed.predictive` (ACC with a dropping braking limit, GCAS, UAM, intersection, satellites),
:mod:`testbed.adaptive` (formation, quadcopter), :mod:`testbed.envelope` (aircraft).
"""
