# @package _global_
# The paper's scale: the task and planner files as they are.
preset_name: paper
