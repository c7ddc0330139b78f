name: wrong-type
motion: {use: kalman}
association:
  use: iou
  params:
    min_iou: "high"
lifecycle: {use: default}
