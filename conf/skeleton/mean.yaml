# Yoshizawa's own pole choice: the mean of the candidates without the farthest ("stability over accuracy").
defaults:
  - default
  - _self_
pole: mean
