# Ray: pip install "slam-ann[cluster]", then
#   slam-ann-train -m data.path=<csv> model.hidden='range(5,65,5)' hydra/launcher=ray_cluster out=<dir>
# ray.init.address: null starts a local Ray; "auto" joins the cluster this node belongs to.
# Options: https://hydra.cc/docs/plugins/ray_launcher/ . The data path must be visible to workers.
defaults:
  - ray
ray:
  init:
    address: null
  remote:
    num_cpus: 1
