# explore/agents/qnet.py: conv trunk over the uint8 observation, optional dueling head.
channels: [16, 32, 32]
hidden: 256
dueling: false
action_mask: false      # never pick a forward move the belief shows would collide (env action_mask)
