name: bellhere
motion: {use: kalman}
association: {use: iou}
