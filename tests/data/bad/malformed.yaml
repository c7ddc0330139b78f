name: broken
motion:
  use: kalman
  params: {alpha: 1.2
association:
  use: iou
