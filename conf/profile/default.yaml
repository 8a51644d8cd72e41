# @package _global_
# The small default profile: the whole pipeline end to end in minutes on a laptop.
profile_name: default
