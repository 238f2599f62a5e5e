# The paper's configuration (Mask-GD on Cornell, after Chu et al.), as overrides of params.yaml.
# For a GPU:   dvc exp run $(python pipelines/overrides.py profiles/paper.yaml)
# It has not been run to completion by this project yet: no GPU was available to it.
dataset: cornell
augment.size: 227                     # Chu: a 320 px centre crop resized to 227
augment.copies: 125                   # 125 views per training image
augment.workers: 8
train_segmenter.model.encoder: vgg16
train_segmenter.model.width: 1.0
train_segmenter.model.decoder_channels: [32, 64, 128, 256]
train_segmenter.model.pretrained: imagenet
train_segmenter.model.input_size: null
train_segmenter.model.inputs: rgb      # the paper segments colour images; rgbh adds height from depth
train_segmenter.max_epochs: 20
train_segmenter.num_workers: 8
train_grasp.model.depth: 101
train_grasp.model.width: 1.0
train_grasp.model.pretrained: imagenet
train_grasp.model.image_size: 600     # Chu upscales the view to 600 px
train_grasp.model.anchor_sizes: [128, 256, 512]   # scales 8, 16, 32 of the stride 16
train_grasp.model.aspect_ratios: [0.5, 1.0, 2.0]
train_grasp.model.rpn_batch_size_per_image: 256
train_grasp.model.rpn_pre_nms_top_n_train: 2000
train_grasp.model.rpn_pre_nms_top_n_test: 1000
train_grasp.model.rpn_post_nms_top_n_train: 2000
train_grasp.model.rpn_post_nms_top_n_test: 300
train_grasp.model.sampled_rois: 128
train_grasp.model.roi_sampling_ratio: 2
train_grasp.model.positive_fraction: 0.25
train_grasp.model.scoring: angle_class  # some angle class beats the background class
train_grasp.optimizer: sgd
train_grasp.lr: 0.0001
train_grasp.max_epochs: 5
train_grasp.batch_size: 8
train_grasp.num_workers: 8
trainer.accelerator: gpu
trainer.precision: bf16-mixed
evaluate.opening_check.finger_margin: 4  # the default's 3 view pixels at 160, scaled to the 227 px view
