"""When not to act: the stop rule, calibration, the out-of-scope detector, the decisions (act /
ask / refuse / stop), ``mmintent calibrate`` and the measures of all of them."""
