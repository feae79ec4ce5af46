# dexrig fuzz seed: flow style, anchors, quoted numbers as floats
defaults: &d {fx: 600.0, fy: 600.0, ppx: 320.0, ppy: 240.0}
color: {fx: 610.5, fy: 611.25, ppx: 319.75, ppy: 241.0}
depth: *d
