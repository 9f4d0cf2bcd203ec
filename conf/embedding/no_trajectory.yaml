# Table 3b: without the trajectory embedding
name: no_trajectory
directive: true
trajectory: false
