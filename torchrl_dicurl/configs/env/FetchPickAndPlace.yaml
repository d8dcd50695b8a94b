# FetchPickAndPlace with the paper's harder goal area (env.goal_area=standard: gymnasium-robotics' own);
# success is the object at the goal at the last step, as HER / HGG report it.
name: FetchPickAndPlace
goal_area: hard
eval_success: final
terminate_on_success: false
