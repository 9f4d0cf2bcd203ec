# Table 3b: without the directive embedding
name: no_directive
directive: false
trajectory: true
