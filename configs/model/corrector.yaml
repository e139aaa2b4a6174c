# The paper's net: reading (m) -> hidden tansig neurons -> corrected distance (m).
hidden: 20
features: [reading]
