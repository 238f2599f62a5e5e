# Fine-tune the synthetic champions on a few labelled real frames (here the 28 Jacquard samples), as
# overrides of params.yaml; the second step of a two-step recipe, after the default `dvc repro`:
#   dvc exp run -n finetune $(python pipelines/overrides.py profiles/finetune.yaml)
# For your own frames, point datasets.<yours> at them and set dataset to it (docs/training.md,
# "Fine-tuning on your own objects"). An alias is fixed to its version when the run starts
# (models/parents/*.json); pin a version (models:/maskgd-segmenter/1) to repeat a fine-tuning exactly
# after the champion moved.
dataset: jacquard_samples
augment.copies: 20                      # few frames: many views of each
train_segmenter.init_from: models:/maskgd-segmenter@champion
train_segmenter.model.input_size: null  # the whole 160 px view (why: docs/benchmarks.md)
train_segmenter.freeze_epochs: 1        # the decoder adapts before the encoder moves
train_segmenter.lr: 0.001
train_segmenter.max_epochs: 3         # passes over the training views (why 3: docs/benchmarks.md)
train_segmenter.keep: best              # a few frames: the parent stays unless an epoch beats it on validation
train_grasp.init_from.maskgd: models:/maskgd-grasp@champion
train_grasp.init_from.whole_image: models:/maskgd-grasp-whole-image@champion
# Each detector's part that trains: none of either, as chosen on the Cornell validation folds over the
# whole network, its heads, a gentler rate and none (docs/benchmarks.md): on a few dozen frames every
# detector training lost to its champion. The segmenter alone learns the frames' objects.
train_grasp.trainable.maskgd: none
train_grasp.trainable.whole_image: none
# The recipe a detector set to train (all, or heads) follows, as measured before.
train_grasp.freeze_epochs: 1
train_grasp.lr: 0.0003
train_grasp.warmup_steps: 10
train_grasp.max_epochs: 4
train_grasp.batch_size: 4               # a few frames, twice the steps
train_grasp.keep: best                  # a few frames: the parent stays unless an epoch beats it on validation
# The real frames are the training data here: no zero-shot check on frames that trained.
evaluate.real_frames: []
