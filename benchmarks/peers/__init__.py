"""Peers of wipcas in ``make bench``: the same closed loop written as a careful user would."""
