# gpinet-train --profile outdoor --config config/train_outdoor.yaml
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
  sigma_d: 0.6
  inlier_threshold: 0.6
  seed_ratio: 0.1
  max_seeds: 100
  k1: 30
  k2: 20
train:
  profile: outdoor
  data_dir: ''              # '' = cache/outdoor/train (gpinet-make-data --profile outdoor)
  val_data_dir: ''          # '' = cache/outdoor/val
  hard_data_dir: ''         # '' = cache/outdoor/hard (hard pairs only, checked every epoch)
  val_fraction: 0.1
  max_val_samples: 64
  max_hard_samples: 32
  select_on: val            # or hard: best.pt by RR on hard_data_dir (a tuning split)
  num_correspondences: 1000
  batch_size: 8
  epochs: 60
  lr: 0.0005                # fine-tuning (init_weights); the release uses 1e-4 for 50 GPU epochs
  weight_decay: 1.0e-06
  lr_decay: 0.98
  spectral_weight: 1.0
  pass1_weight: 0.0
  grad_clip: 0.0
  hard_warmup_epochs: 2      # curriculum: hard pairs phased in over the first 2 epochs
  # Fine-tune the weights trained on the old 0.3 m front end on today's 0.5 m one.
  init_weights: weights/gpinet_outdoor.pt
  checkpoint_minutes: 5.0
  seed: 0
  num_threads: 1            # one core: the machine is shared
