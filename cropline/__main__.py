from cropline.cli import main

main()
