# gpinet-train --profile indoor --config config/train_indoor.yaml
# model: ModelConfig fields (gpinet_ros/core/model/config.py); train: TrainConfig
# (gpinet_ros/learning/config.py). Caches: gpinet-make-data (see learning/data.py).
model:
  channels: 64              # fast CPU variant; the paper uses 128 channels, 12 layers
  num_layers: 4
  groups: 4
  use_oi: true
  use_gfa: true
  use_dmg: true
  gfa_cross_attention: false
  released_code_variant: false
  num_passes: 2
  sigma_d: 0.1
  inlier_threshold: 0.1
  seed_ratio: 0.1
  max_seeds: 100
  k1: 30
  k2: 20
train:
  profile: indoor
  data_dir: ''              # '' = cache/indoor/train (gpinet-make-data --profile indoor)
  val_data_dir: ''          # '' = cache/indoor/val
  hard_data_dir: ''         # '' = cache/indoor/hard (hard pairs only, checked every epoch)
  val_fraction: 0.1
  max_val_samples: 64
  max_hard_samples: 32
  select_on: val            # or hard: best.pt by RR on hard_data_dir (a tuning split)
  num_correspondences: 1000
  batch_size: 8
  epochs: 50
  lr: 0.0005                # fine-tuning the shipped indoor weights on the curriculum; the release uses 1e-4 for 50 GPU epochs
  weight_decay: 1.0e-06
  lr_decay: 0.98
  spectral_weight: 1.0
  pass1_weight: 0.0
  grad_clip: 0.0
  hard_warmup_epochs: 2      # curriculum: hard pairs phased in over the first 2 epochs
  init_weights: weights/gpinet_indoor.pt   # fine-tune the shipped weights (same 5 cm front end)
  checkpoint_minutes: 5.0
  seed: 0
  num_threads: 1            # one core: the machine is shared
