# App. C horizon table: follow each waypoint until reached
name: unlimited
steps: null
