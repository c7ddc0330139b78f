name: unknown-param
motion:
  use: kalman
  params:
    alpha: 1.2
    dtt: 0.15
association: {use: iou}
lifecycle: {use: default}
