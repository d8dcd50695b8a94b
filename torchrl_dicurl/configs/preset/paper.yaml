# @package _global_
# preset=paper: where the paper's text and the authors' code differ, follow the text
# (docs/fidelity.md); where the text is silent, keep the library's defaults.
curriculum:
  reverse_variance: beta        # Eq. 9: sigma_k^2 = beta_k
  q_action: deterministic       # Eq. 11: Q(s, g_0, pi(s, g_0))
  q_critic: min
  aim_goal: task                # Eq. 11: r(g_0, g_d), the task's goal
  aim_term_scale: 2sigma        # Sec. 3.3: (f - mu) / (2 sigma)
  aim_fit: mean
  denoise_target: achieved      # Eq. 10: achieved goals of the replay buffer
  residual_goals: false         # not in the paper
  pool_order: uniform           # Algorithm 2 samples the curriculum goal from the selected set
