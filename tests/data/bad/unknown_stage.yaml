name: unknown-stage
motion:
  use: kalmann
association: {use: iou}
lifecycle: {use: default}
