# @package _global_
# The paper's budgets.
profile_name: paper
