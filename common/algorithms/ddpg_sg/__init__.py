"""DDPG with stochastic guidance (Xie et al. 2020): acting.py, learning.py, networks.py, switch.py."""
