extends: /etc/passwd
motion: {use: kalman}
