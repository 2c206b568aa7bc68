"""When not to act, in the models layer (``models/classifier.py`` uses it): the stop rule,
calibration, the out-of-scope detector and the decisions (act / ask / refuse / stop).
``mmintent calibrate`` and the figures are in the evaluation layer
(``evaluation/calibrate.py``, ``evaluation/scope.py``)."""
